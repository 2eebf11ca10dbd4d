//! `sea export`: a record turned into the trace of the in-process harness
//! (same columns, same `sample_of` mapping), with a completeness check.

use std::collections::BTreeMap;

use sea_core::msg::{CommandMsg, EstimateMsg, StateMsg};
use sea_core::Config;

use crate::harness::{sample_of, Sample};
use crate::record::{Frame, Record};

/// A record's cycles as trace samples.
#[derive(Debug, Clone)]
pub struct Exported {
    /// One sample per complete cycle, in cycle order.
    pub samples: Vec<Sample>,
    /// Cycles (below the last one recorded) missing a state, estimate or command.
    pub missing: Vec<u64>,
    /// The config from the header.
    pub config: Config,
}

/// Map a record to trace samples. The torque applied over cycle k is the
/// `u_applied_nm` reported with state k+1.
pub fn export(record: &Record) -> anyhow::Result<Exported> {
    let config = Config::load(Some(&record.header.config_toml), &[])?;
    let mut states: BTreeMap<u64, StateMsg> = BTreeMap::new();
    let mut estimates: BTreeMap<u64, EstimateMsg> = BTreeMap::new();
    let mut commands: BTreeMap<u64, CommandMsg> = BTreeMap::new();
    for f in &record.frames {
        match f {
            Frame::State(s) => {
                states.insert(s.seq, *s);
            }
            Frame::Estimate(e) => {
                estimates.insert(e.seq, *e);
            }
            Frame::Command(c) => {
                commands.insert(c.seq, *c);
            }
            Frame::Params(_) | Frame::Status(_) => {}
        }
    }
    let last = states.keys().next_back().copied().unwrap_or(0);
    let period = config.timing.sample_period_s;
    let mut samples = Vec::new();
    let mut missing = Vec::new();
    for k in 0..last {
        match (states.get(&k), estimates.get(&k), commands.get(&k), states.get(&(k + 1))) {
            (Some(s), Some(e), Some(c), Some(next)) => {
                samples.push(sample_of(s, e, c, next.u_applied_nm, &config.nominal, false, period));
            }
            _ => missing.push(k),
        }
    }
    Ok(Exported { samples, missing, config })
}
