//! `sea export`: a record turned into the trace of the in-process harness
//! (same columns, same `sample_of` mapping), with a completeness check.

use std::collections::BTreeMap;

use sea_core::msg::{CommandMsg, PredictionMsg, SafetyMsg, StateMsg};
use sea_core::Config;

use crate::harness::{sample_of, Sample};
use crate::record::{Frame, Record};

/// A record's cycles as trace samples.
#[derive(Debug, Clone)]
pub struct Exported {
    /// One sample per complete cycle, in cycle order.
    pub samples: Vec<Sample>,
    /// Cycles (below the last one recorded) missing a state or a command.
    pub missing: Vec<u64>,
    /// How many cycles lack each kind: [state, prediction, command].
    pub missing_by_kind: [u64; 3],
    /// The config from the header.
    pub config: Config,
    /// How drive-io ended its periods: [normal, on the held command, safe state, of those without a fresh enable].
    pub periods: [u64; 4],
}

/// A record's cycle messages by `seq` (the newest wins for a repeated seq).
#[derive(Debug, Clone, Default)]
pub struct Cycles {
    /// States by cycle.
    pub states: BTreeMap<u64, StateMsg>,
    /// Predictions by the cycle they predict.
    pub predictions: BTreeMap<u64, PredictionMsg>,
    /// Commands by cycle.
    pub commands: BTreeMap<u64, CommandMsg>,
    /// Safety heartbeats by cycle.
    pub safeties: BTreeMap<u64, SafetyMsg>,
}

/// Index a record's state, prediction, command and heartbeat frames by cycle.
pub fn cycles(record: &Record) -> Cycles {
    let mut c = Cycles::default();
    for f in &record.frames {
        match f {
            Frame::State(s) => {
                c.states.insert(s.seq, *s);
            }
            Frame::Prediction(p) => {
                c.predictions.insert(p.seq, *p);
            }
            Frame::Command(m) => {
                c.commands.insert(m.seq, *m);
            }
            Frame::Safety(h) => {
                c.safeties.insert(h.seq, *h);
            }
            Frame::Params(_) | Frame::Status(_) | Frame::Operator(_) | Frame::Setpoint(_) | Frame::Ack(_) => {}
        }
    }
    c
}

/// Map a record to trace samples. The torque applied over cycle k is the
/// `u_applied_nm` reported with state k+1.
pub fn export(record: &Record) -> anyhow::Result<Exported> {
    let config = Config::load(Some(&record.header.config_toml), &[])?;
    let Cycles { states, predictions, commands, safeties } = cycles(record);
    let last = states.keys().next_back().copied().unwrap_or(0);
    let period = config.timing.sample_period_s;
    let mut samples = Vec::new();
    let mut missing = Vec::new();
    let mut missing_by_kind = [0u64; 3];
    for k in 0..last {
        missing_by_kind[0] += u64::from(!states.contains_key(&k));
        missing_by_kind[1] += u64::from(!predictions.contains_key(&k));
        missing_by_kind[2] += u64::from(!commands.contains_key(&k));
        match (states.get(&k), commands.get(&k), states.get(&(k + 1))) {
            (Some(s), Some(c), Some(next)) => {
                let tripped = safeties.get(&k).is_some_and(|h| h.enable == 0);
                samples.push(sample_of(s, c, (next.u_applied_nm, next.flags), &config.nominal, tripped, period));
            }
            _ => missing.push(k),
        }
    }
    let mut periods = [0u64; 4];
    for st in states.values().skip(1) {
        use sea_core::msg::{STATE_FLAG_DISABLED, STATE_FLAG_FALLBACK, STATE_FLAG_SAFE};
        let i = if st.flags & STATE_FLAG_SAFE != 0 {
            2
        } else if st.flags & STATE_FLAG_FALLBACK != 0 {
            1
        } else {
            0
        };
        periods[i] += 1;
        periods[3] += u64::from(st.flags & STATE_FLAG_DISABLED != 0);
    }
    Ok(Exported { samples, missing, missing_by_kind, config, periods })
}

/// The last status each process published in the record, in role order.
pub fn last_statuses(record: &Record) -> Vec<sea_core::msg::StatusMsg> {
    let mut last: BTreeMap<u32, sea_core::msg::StatusMsg> = BTreeMap::new();
    for f in &record.frames {
        if let Frame::Status(s) = f {
            last.insert(s.role, *s);
        }
    }
    last.into_values().collect()
}

/// Process name of a status message's role number.
pub fn role_name(role: u32) -> &'static str {
    sea_core::msg::Role::from_u32(role).map_or("unknown", sea_core::msg::Role::name)
}
