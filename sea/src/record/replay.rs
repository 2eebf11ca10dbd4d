//! `sea replay FILE [--from-cycle K]`: the pure stages of the observer and
//! the controller re-run on the inputs a recorded run gave them, their
//! outputs compared field by field (bit for bit, all but the `t_ns` stamp)
//! with what the processes published.
//!
//! What each process was given is in the record:
//! - observer: the states; the torque it assumed for each prediction
//!   (`u_assumed_nm`: the command, or the last one when the command was
//!   late); its parameter requests between the phases of the cycle before
//!   the one its answers name (where they take effect);
//! - controller: the states; the prediction of each cycle, unless its
//!   command says it ran without an estimate (the prediction came too late:
//!   it is recorded but was not used); its requests at the cycles its answers
//!   name. It ran on the cycles it answered: a cycle it skipped is a gap for
//!   it, as in the process.
//!
//! With the inputs complete the outputs are identical. Otherwise the first
//! divergence is reported with the cycle, the field, both values and the
//! input that is missing, if one is.

use std::collections::BTreeMap;

use sea_core::msg::{
    AckMsg, CommandMsg, ParamsMsg, PredictionMsg, Role, SetpointMsg, StateMsg, COMMAND_FLAG_NO_ESTIMATE,
    PREDICTION_FLAG_SEED, PREDICTION_FLAG_VALID,
};
use sea_core::Config;
use serde::Serialize;

use crate::record::fields::{flatten, Value};
use crate::record::{Frame, Record};

/// The first output that differs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Divergence {
    /// Cycle of the output.
    pub cycle: u64,
    /// The field (`u_nm`, `dis[1]`, ...).
    pub field: String,
    /// What the process published.
    pub recorded: String,
    /// What the stage computes.
    pub replayed: String,
    /// A missing input that explains it, if any.
    pub why: Option<String>,
}

/// One role's replay.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoleReplay {
    /// The role.
    pub role: &'static str,
    /// Outputs compared.
    pub compared: u64,
    /// Outputs identical before the first divergence (all, without one).
    pub identical: u64,
    /// The first divergence.
    pub divergence: Option<Divergence>,
}

/// Both replays.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Replay {
    /// The observer's.
    pub observer: RoleReplay,
    /// The controller's.
    pub controller: RoleReplay,
}

/// The record's messages by cycle and in order.
struct Inputs {
    states: BTreeMap<u64, StateMsg>,
    predictions: Vec<PredictionMsg>,
    by_cycle: BTreeMap<u64, PredictionMsg>,
    commands: Vec<CommandMsg>,
    params: BTreeMap<u64, ParamsMsg>,
    setpoints: BTreeMap<u64, SetpointMsg>,
    /// Accepted requests by role and cycle: request ids, in answer order.
    acks: BTreeMap<(u32, u64), Vec<u64>>,
}

fn inputs(record: &Record) -> Inputs {
    let mut i = Inputs {
        states: BTreeMap::new(),
        predictions: Vec::new(),
        by_cycle: BTreeMap::new(),
        commands: Vec::new(),
        params: BTreeMap::new(),
        setpoints: BTreeMap::new(),
        acks: BTreeMap::new(),
    };
    for f in &record.frames {
        match f {
            Frame::State(s) => {
                i.states.insert(s.seq, *s);
            }
            Frame::Prediction(p) => {
                i.predictions.push(*p);
                i.by_cycle.insert(p.seq, *p);
            }
            Frame::Command(c) => i.commands.push(*c),
            Frame::Params(p) => {
                i.params.insert(p.request_id, *p);
            }
            Frame::Setpoint(s) => {
                i.setpoints.insert(s.request_id, *s);
            }
            Frame::Ack(AckMsg { request_id, seq, role, .. }) => {
                i.acks.entry((*role, *seq)).or_default().push(*request_id);
            }
            _ => {}
        }
    }
    i
}

/// The first field where `recorded` and `replayed` differ, but for their stamps.
fn differ(recorded: Frame, replayed: Frame) -> anyhow::Result<Option<(String, Value, Value)>> {
    Ok(flatten(&recorded)?.first_difference(&flatten(&replayed)?, &["t_ns"]))
}

fn divergence(cycle: u64, (field, recorded, replayed): (String, Value, Value), why: Option<String>) -> Divergence {
    Divergence { cycle, field, recorded: recorded.to_string(), replayed: replayed.to_string(), why }
}

/// Replay the observer over its recorded predictions from cycle `from`.
fn observer(config: &Config, i: &Inputs, from: u64) -> anyhow::Result<RoleReplay> {
    let mut stage = observer::stage::ObserverStage::new(config)?;
    let mut out = RoleReplay { role: Role::Observer.name(), compared: 0, identical: 0, divergence: None };
    let seeds: std::collections::BTreeSet<u64> =
        i.predictions.iter().filter(|p| p.flags & PREDICTION_FLAG_SEED != 0).map(|p| p.seq).collect();
    let mut last: Option<u64> = None;
    for p in i.predictions.iter().filter(|p| p.seq >= from) {
        // Predictions missing from the record: the stage's inputs between them are unknown.
        let gap = last
            .filter(|&l| p.seq > l + 1)
            .map(|l| format!("the observer's outputs of cycles {}..{} are not in the record", l + 1, p.seq - 1));
        last = Some(p.seq);
        // A seed is the answer to a state; a prediction of cycle k+1 follows state k.
        let is_seed = p.flags & PREDICTION_FLAG_SEED != 0;
        let k = if is_seed { p.seq } else { p.seq - 1 };
        if is_seed {
            let Some(state) = i.states.get(&k) else {
                return Ok(missing(out, k, format!("the state of cycle {k} is not in the record")));
            };
            out.compared += 1;
            match stage.on_state(state, state.t_ns) {
                Some(r) => match differ(Frame::Prediction(*p), Frame::Prediction(r))? {
                    None => out.identical += 1,
                    Some(d) => return Ok(diverged(out, k, d, gap)),
                },
                None => return Ok(missing(out, k, "the stage did not seed here (it had not lost its state)".into())),
            }
            continue;
        }
        let Some(state) = i.states.get(&k) else {
            return Ok(missing(out, k, format!("the state of cycle {k} is not in the record")));
        };
        // The seed, if any, took the state already.
        if !seeds.contains(&k) {
            let _ = stage.on_state(state, state.t_ns);
        }
        // The observer's answer names the cycle the change takes effect in, the next one.
        for id in i.acks.get(&(Role::Observer as u32, k + 1)).into_iter().flatten() {
            if let Some(params) = i.params.get(id) {
                stage.on_params(params, k, 0);
            }
        }
        let assumed = CommandMsg { seq: k, u_nm: p.u_assumed_nm, ..CommandMsg::default() };
        let Some(r) = stage.predict(Some(&assumed), p.t_ns) else { continue };
        out.compared += 1;
        match differ(Frame::Prediction(*p), Frame::Prediction(r))? {
            None => out.identical += 1,
            Some(d) => return Ok(diverged(out, p.seq, d, gap)),
        }
    }
    Ok(out)
}

fn missing(mut out: RoleReplay, cycle: u64, why: String) -> RoleReplay {
    out.divergence =
        Some(Divergence { cycle, field: "(input)".into(), recorded: "-".into(), replayed: "-".into(), why: Some(why) });
    out
}

fn diverged(mut out: RoleReplay, cycle: u64, d: (String, Value, Value), why: Option<String>) -> RoleReplay {
    out.divergence = Some(divergence(cycle, d, why));
    out
}

/// Replay the controller over its recorded commands from cycle `from`.
fn controller(config: &Config, i: &Inputs, from: u64) -> anyhow::Result<RoleReplay> {
    let mut stage = controller::stage::ControllerStage::new(config)?;
    let mut out = RoleReplay { role: Role::Controller.name(), compared: 0, identical: 0, divergence: None };
    for c in i.commands.iter().filter(|c| c.seq >= from) {
        let k = c.seq;
        let Some(state) = i.states.get(&k) else {
            return Ok(missing(out, k, format!("the state of cycle {k} is not in the record")));
        };
        for id in i.acks.get(&(Role::Controller as u32, k)).into_iter().flatten() {
            if let Some(params) = i.params.get(id) {
                stage.on_params(params, k, 0);
            } else if let Some(setpoint) = i.setpoints.get(id) {
                stage.on_setpoint(setpoint, k, 0);
            }
        }
        let recorded = i.by_cycle.get(&k);
        // Recorded but too late for the controller: its command says it had no estimate.
        let used =
            recorded.filter(|p| !(c.flags & COMMAND_FLAG_NO_ESTIMATE != 0 && p.flags & PREDICTION_FLAG_VALID != 0));
        let r = stage.on_inputs(state, used, c.t_ns);
        out.compared += 1;
        match differ(Frame::Command(*c), Frame::Command(r))? {
            None => out.identical += 1,
            Some(d) => {
                let why = (recorded.is_none() && c.flags & COMMAND_FLAG_NO_ESTIMATE == 0)
                    .then(|| format!("the prediction of cycle {k}, which the controller used, is not in the record"));
                return Ok(diverged(out, k, d, why));
            }
        }
    }
    Ok(out)
}

/// Replay `record` from cycle `from` (0: the whole run).
pub fn replay(record: &Record, from: u64) -> anyhow::Result<Replay> {
    let config = Config::load(Some(&record.header.config_toml), &[])?;
    let i = inputs(record);
    Ok(Replay { observer: observer(&config, &i, from)?, controller: controller(&config, &i, from)? })
}

/// One line per role.
pub fn describe(r: &RoleReplay) -> String {
    match &r.divergence {
        None => format!("{}: {} outputs replayed, all identical", r.role, r.compared),
        Some(d) => format!(
            "{}: identical for {} outputs, then cycle {} differs in {}: recorded {}, replayed {}{}",
            r.role,
            r.identical,
            d.cycle,
            d.field,
            d.recorded,
            d.replayed,
            d.why.as_ref().map_or(String::new(), |w| format!(" (why: {w})"))
        ),
    }
}
