//! One cycle of the observer process, the same in the process and in the
//! in-process harness: seed on the first state, then update with x(k) and
//! the torque applied over the last period.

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
}

impl ObserverStage {
    /// An unseeded observer from the config.
    pub fn new(config: &Config) -> Result<Self, ObserverError> {
        Ok(Self {
            dob: DisturbanceObserver::new(&config.nominal, config.timing.sample_period_s, &config.observer)?,
            seeded: false,
            config: config.clone(),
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
        }
        let valid = self.dob.update(&x, state.u_applied_nm).is_ok() && self.seeded;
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
