//! One cycle of the observer, the same in the process and in the in-process
//! harness, in the two phases of the split form (see the crate docs):
//!
//! 1. [`ObserverStage::on_state`]: x(k) and the torque applied over the last
//!    period bring the observer to cycle k. On the first state, after a gap
//!    in the states (a stall longer than the input queue, drive-io
//!    restarted) it seeds instead and returns the complete estimate of cycle
//!    k, to be published at once (a prediction whose completion is itself).
//! 2. [`ObserverStage::predict`]: with the command of cycle k (or, when it
//!    never came, the last one: the completion corrects any assumed torque
//!    exactly) the prediction of cycle k+1, which the controller completes
//!    with x(k+1).
//!
//! Seeded mid-run, its estimates are marked invalid for about 8/g while they
//! settle (the controller runs degraded meanwhile and blends back).
//! Parameter requests go between the two phases: a bandwidth change re-seeds
//! the auxiliary state at x(k) (bumpless) and the next prediction carries
//! the new bandwidth, so the controller switches at the same cycle.

use sea_core::msg::{
    AckMsg, CommandMsg, ParamsMsg, PredictionMsg, Role, StateMsg, PREDICTION_FLAG_SEED, PREDICTION_FLAG_STATE,
    PREDICTION_FLAG_VALID,
};
use sea_core::request::{validate_params, RequestError};
use sea_core::{Config, Estimate};

use crate::{Observer, ObserverError, Prediction};

/// The observer with its seeding logic.
#[derive(Debug, Clone)]
pub struct ObserverStage {
    dob: Observer,
    seeded: bool,
    config: Config,
    /// Estimates are marked invalid before this cycle (settling after a re-seed).
    settled_from: u64,
    /// The state of the cycle the observer is at, until its prediction is made.
    current: Option<StateMsg>,
    /// The last state taken (gaps are measured against it).
    last_seq: Option<u64>,
    /// The observer accepted the current cycle's inputs.
    inputs_ok: bool,
    /// The last command's torque (the assumption when a command is missing), N m.
    last_command_nm: f64,
}

impl ObserverStage {
    /// An unseeded observer from the config.
    pub fn new(config: &Config) -> Result<Self, ObserverError> {
        Ok(Self {
            dob: Observer::new(&config.nominal, config.timing.sample_period_s, &config.observer)?,
            seeded: false,
            config: config.clone(),
            settled_from: 0,
            current: None,
            last_seq: None,
            inputs_ok: false,
            last_command_nm: 0.0,
        })
    }

    /// Re-seed from the next state.
    pub fn reseed(&mut self) {
        self.seeded = false;
    }

    /// The observer itself.
    pub fn observer(&self) -> &Observer {
        &self.dob
    }

    /// Apply a parameter request between the two phases (bumpless), checked
    /// whole first (the poles too, so a request is refused everywhere or
    /// nowhere). On error nothing changes.
    pub fn apply(&mut self, params: &ParamsMsg) -> Result<(), RequestError> {
        validate_params(&self.config, params)?;
        let g = params.dob_bandwidth_rad_s;
        if g != self.dob.bandwidth_rad_s() {
            self.dob.set_bandwidth(g).map_err(|e| RequestError {
                field: "dob_bandwidth_rad_s".into(),
                value: g.to_string(),
                allowed: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// Apply a parameter request between the two phases of cycle `seq` and
    /// answer it (stamped `t_ns`); the change takes effect in the prediction
    /// of cycle `seq + 1`.
    pub fn on_params(&mut self, params: &ParamsMsg, seq: u64, t_ns: u64) -> AckMsg {
        let result = self.apply(params).map_err(|e| e.to_string());
        let mut ack = AckMsg::answer(Role::Observer, params.request_id, seq + 1, t_ns, result);
        ack.dob_bandwidth_rad_s = self.dob.bandwidth_rad_s();
        ack
    }

    /// Phase one: take the state of cycle `state.seq`. Returns the seed
    /// message (stamped `t_ns`) when the observer (re)seeded on it.
    pub fn on_state(&mut self, state: &StateMsg, t_ns: u64) -> Option<PredictionMsg> {
        if self.last_seq.is_some_and(|last| state.seq != last + 1) {
            // A gap, or drive-io restarted: start again from the measured state.
            self.seeded = false;
        }
        self.last_seq = Some(state.seq);
        self.current = Some(*state);
        let x = state.state();
        if !self.seeded && x.is_finite() {
            self.dob.reset(&x);
            self.seeded = true;
            if state.seq > 0 {
                // Mid-run (a restart, a gap): the estimate starts from zero and
                // needs ~8 time constants 1/g to settle; until then it is not offered.
                let settle = (8.0 / (self.dob.bandwidth_rad_s() * self.config.timing.sample_period_s)).ceil() as u64;
                self.settled_from = state.seq + settle;
            }
            self.inputs_ok = self.dob.update(&x, state.u_applied_nm).is_ok();
            let seed = Prediction { estimate: *self.dob.estimate(), x_ref: x, u_assumed_nm: state.u_applied_nm };
            return Some(self.message(state.seq, &seed, true, true, t_ns));
        }
        self.inputs_ok = self.dob.complete(&x, state.u_applied_nm).is_ok() && self.seeded;
        None
    }

    /// Phase two: the prediction of the cycle after the current one, from
    /// its command (None when it never came: the last command is assumed),
    /// stamped `t_ns`. None if no state was taken since the last prediction.
    pub fn predict(&mut self, command: Option<&CommandMsg>, t_ns: u64) -> Option<PredictionMsg> {
        let state = self.current.take()?;
        if let Some(c) = command.filter(|c| c.seq == state.seq && c.u_nm.is_finite()) {
            self.last_command_nm = c.u_nm;
        }
        let prediction = self.dob.predict(self.last_command_nm);
        let accepted = prediction.is_ok();
        let p = prediction.unwrap_or(Prediction {
            estimate: Estimate::default(),
            x_ref: state.state(),
            u_assumed_nm: self.last_command_nm,
        });
        Some(self.message(state.seq + 1, &p, false, accepted, t_ns))
    }

    /// The message for cycle `seq`.
    fn message(&self, seq: u64, p: &Prediction, seed: bool, accepted: bool, t_ns: u64) -> PredictionMsg {
        let valid = accepted && self.inputs_ok && seq >= self.settled_from && p.estimate.is_finite();
        let flags = if seed { PREDICTION_FLAG_SEED } else { 0 }
            | if valid { PREDICTION_FLAG_VALID } else { 0 }
            | if p.estimate.state.is_some() { PREDICTION_FLAG_STATE } else { 0 };
        PredictionMsg {
            seq,
            t_ns,
            dis: p.estimate.dis.into(),
            dis_dot: p.estimate.dis_dot.into(),
            dis_ddot: p.estimate.dis_ddot.into(),
            x_ref: p.x_ref.vector().into(),
            x_hat: p.estimate.state.unwrap_or_default().into(),
            u_assumed_nm: p.u_assumed_nm,
            bandwidth_rad_s: self.dob.bandwidth_rad_s(),
            flags,
            reserved: 0,
        }
    }
}
