//! One cycle of the observer process, the same in the process and in the
//! in-process harness: seed on the first state, then update with x(k) and
//! the torque applied over the last period. Seeded mid-run, its estimates are
//! marked invalid for about 8/g while they settle (the controller runs
//! degraded meanwhile and blends back).

use sea_core::msg::{EstimateMsg, ParamsMsg, StateMsg};
use sea_core::request::{validate_params, RequestError};
use sea_core::Config;

use crate::{DisturbanceObserver, ObserverError};

/// The observer with its seeding logic.
#[derive(Debug, Clone)]
pub struct ObserverStage {
    dob: DisturbanceObserver,
    seeded: bool,
    config: Config,
    /// Estimates are marked invalid before this cycle (settling after a re-seed).
    settled_from: u64,
}

impl ObserverStage {
    /// An unseeded observer from the config.
    pub fn new(config: &Config) -> Result<Self, ObserverError> {
        Ok(Self {
            dob: DisturbanceObserver::new(&config.nominal, config.timing.sample_period_s, &config.observer)?,
            seeded: false,
            config: config.clone(),
            settled_from: 0,
        })
    }

    /// Re-seed from the next state (after a restart or a gap in the input).
    pub fn reseed(&mut self) {
        self.seeded = false;
    }

    /// The observer itself.
    pub fn observer(&self) -> &DisturbanceObserver {
        &self.dob
    }

    /// Apply a parameter request between cycles (bumpless), checked whole
    /// first (the poles too, so a request is refused everywhere or nowhere).
    /// On error nothing changes.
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

    /// The estimate of cycle `state.seq`, stamped `t_ns`.
    pub fn on_state(&mut self, state: &StateMsg, t_ns: u64) -> EstimateMsg {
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
        }
        let valid = self.dob.update(&x, state.u_applied_nm).is_ok() && self.seeded && state.seq >= self.settled_from;
        let e = self.dob.estimate();
        EstimateMsg {
            seq: state.seq,
            t_ns,
            dis: e.dis.into(),
            dis_dot: e.dis_dot.into(),
            dis_ddot: e.dis_ddot.into(),
            bandwidth_rad_s: self.dob.bandwidth_rad_s(),
            valid: u32::from(valid),
            reserved: 0,
        }
    }
}
