//! `sea export`: a record turned into the trace of the in-process harness
//! (same columns, same `sample_of` mapping), with a completeness check.

use std::collections::BTreeMap;

use sea_core::msg::{
    CommandMsg, PredictionMsg, SafetyMsg, StateMsg, SAFETY_FLAG_ARMING, STATE_FLAG_DISABLED, STATE_FLAG_FALLBACK,
    STATE_FLAG_HORIZON, STATE_FLAG_LIMIT, STATE_FLAG_SAFE,
};
use sea_core::Config;

use crate::record::{Frame, Record};
use crate::sim::harness::{sample_of, Sample};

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
    /// How drive-io ended its periods.
    pub periods: Periods,
}

/// How drive-io ended its periods (from the flags of the state after each).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Periods {
    /// Ran on their command.
    pub normal: u64,
    /// Ran on the controller's horizon (no fresh command).
    pub horizon: u64,
    /// Before the first normal one (start-up: the others' first answers were on their way).
    pub startup: u64,
    /// In the safe state after start-up.
    pub safe: u64,
    /// Why, with counts.
    pub safe_causes: BTreeMap<String, u64>,
}

/// Why drive-io spent the period that `next` reports in the safe state
/// (`heartbeat`: the supervisor's for that period, if any).
fn safe_cause(next: &StateMsg, heartbeat: Option<&SafetyMsg>) -> String {
    if next.flags & STATE_FLAG_LIMIT != 0 {
        return "drive-io's own limit check".into();
    }
    if next.flags & STATE_FLAG_DISABLED != 0 {
        return match heartbeat.filter(|h| h.enable == 0) {
            Some(h) => format!("trip: {}", h.text.as_string()),
            None => "no lease: the supervisor's heartbeats were late".into(),
        };
    }
    if next.flags & STATE_FLAG_FALLBACK != 0 {
        return "no command beyond drive.command_budget_cycles".into();
    }
    "other".into()
}

/// Classify every period of a record's cycles.
pub fn periods(c: &Cycles) -> Periods {
    let abnormal = STATE_FLAG_SAFE | STATE_FLAG_FALLBACK | STATE_FLAG_DISABLED;
    let first_normal = c.states.iter().skip(1).find(|(_, s)| s.flags & abnormal == 0).map_or(u64::MAX, |(k, _)| k - 1);
    let mut p = Periods::default();
    // State k reports how period k-1 ended.
    for (k, next) in c.states.iter().skip(1) {
        if next.flags & STATE_FLAG_SAFE == 0 {
            if next.flags & STATE_FLAG_HORIZON != 0 {
                p.horizon += 1;
            } else {
                p.normal += 1;
            }
        } else if k - 1 < first_normal {
            p.startup += 1;
        } else {
            p.safe += 1;
            *p.safe_causes.entry(safe_cause(next, c.safeties.get(&(k - 1)))).or_insert(0) += 1;
        }
    }
    p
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
            _ => {}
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
                // The safe state of a trip; arming (torque not yet enabled) is not one.
                let tripped = safeties.get(&k).is_some_and(|h| h.enable == 0 && h.flags & SAFETY_FLAG_ARMING == 0);
                samples.push(sample_of(s, c, (next.u_applied_nm, next.flags), &config.nominal, tripped, period));
            }
            _ => missing.push(k),
        }
    }
    let periods = periods(&Cycles { states, predictions, commands, safeties });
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
