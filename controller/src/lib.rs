//! Force controllers for the SEA (docs/design/control.md sections 3-4) and the baselines
//! they are compared with, all behind [`ForceController`].
//!
//! Every controller is a pure state machine: no clock, no I/O, no allocation
//! per step. The sample period is fixed at construction.

mod baselines;
mod dfdob;
mod excite;
pub mod extrapolate;
pub mod process;
pub mod reference;
pub mod stage;
pub mod stream;

pub use baselines::{Cascade, Pid, VelocityDob};
pub use dfdob::DfDob;
pub use excite::Excitation;

use sea_core::config::ControllerKind;
use sea_core::model::DisturbanceTorques;
use sea_core::{Config, ForceRef, ModelError, State};
use thiserror::Error;

/// Why a controller step produced no command.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ControlError {
    /// The measured state, the reference or the estimate is not finite.
    #[error("non-finite controller input: {0}")]
    NonFinite(&'static str),
}

/// Everything a controller reads in one cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlInput {
    /// Measured state at this sample.
    pub x: State,
    /// Force reference and its derivatives at this sample.
    pub reference: ForceRef,
    /// Disturbance torques from the DOb; `None` when no estimate is available.
    pub disturbance: Option<DisturbanceTorques>,
}

/// What a controller produces in one cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlOutput {
    /// Motor torque command, N m (already limited to `controller.u_max_nm`).
    pub u_nm: f64,
    /// Flat output `y` (reference link angle), rad. Baselines report the measured link angle.
    pub y_rad: f64,
    /// Reference state `[q1, q1', q2, q2']` (baselines: the measured state).
    pub x_ref: [f64; 4],
    /// True when the command was clipped at the output limit.
    pub saturated: bool,
}

/// A force controller: one call per control sample.
pub trait ForceController {
    /// Re-seed internal state from the measured state so a (re)start does not kick.
    fn reset(&mut self, x: &State);
    /// Compute the command for this sample.
    fn step(&mut self, input: &ControlInput) -> Result<ControlOutput, ControlError>;
}

/// The controller a config selects (static dispatch, no allocation).
#[derive(Debug, Clone)]
pub enum AnyController {
    /// Differential flatness + state feedback + DOb.
    DfDob(DfDob),
    /// PID on spring torque with feed-forward.
    Pid(Pid),
    /// Cascade force / motor-velocity loops.
    Cascade(Cascade),
    /// Cascade with a DOb on the motor-velocity loop.
    VelocityDob(VelocityDob),
    /// Torque excitation with a centring PD (`sea identify`).
    Excitation(Excitation),
}

impl AnyController {
    /// Build the controller `config.controller.kind` names.
    pub fn from_config(config: &Config) -> Result<Self, ModelError> {
        let c = &config.controller;
        let t = config.timing.sample_period_s;
        let m = &config.nominal;
        Ok(match c.kind {
            ControllerKind::Dfdob => {
                Self::DfDob(DfDob::new(m, t, &c.poles_rad_s, c.gain_design, c.u_max_nm, c.zoh_compensation)?)
            }
            ControllerKind::Pid => Self::Pid(Pid::new(m, t, c.pid, c.u_max_nm)),
            ControllerKind::Cascade => Self::Cascade(Cascade::new(m, t, c.cascade, c.u_max_nm)),
            ControllerKind::Vdob => Self::VelocityDob(VelocityDob::new(m, t, c.vdob, c.u_max_nm)),
            ControllerKind::Excite => Self::Excitation(Excitation::new(m, c.excite, c.u_max_nm)),
        })
    }

    fn inner(&mut self) -> &mut dyn ForceController {
        match self {
            Self::DfDob(c) => c,
            Self::Pid(c) => c,
            Self::Cascade(c) => c,
            Self::VelocityDob(c) => c,
            Self::Excitation(c) => c,
        }
    }
}

impl ForceController for AnyController {
    fn reset(&mut self, x: &State) {
        self.inner().reset(x)
    }

    fn step(&mut self, input: &ControlInput) -> Result<ControlOutput, ControlError> {
        self.inner().step(input)
    }
}

/// Reject non-finite inputs before they reach any controller state.
fn check_input(input: &ControlInput) -> Result<(), ControlError> {
    if !input.x.is_finite() {
        return Err(ControlError::NonFinite("state"));
    }
    let r = &input.reference;
    if !(r.f_nm.is_finite() && r.df_nm_s.is_finite() && r.ddf_nm_s2.is_finite()) {
        return Err(ControlError::NonFinite("reference"));
    }
    if let Some(d) = &input.disturbance {
        if !(d.d1_nm.is_finite() && d.d2_nm.is_finite() && d.d2_dot_nm_s.is_finite() && d.d2_ddot_nm_s2.is_finite()) {
            return Err(ControlError::NonFinite("disturbance estimate"));
        }
    }
    Ok(())
}

/// Clip `u` to `±limit`; returns the clipped value and whether it was clipped.
fn limit(u: f64, limit: f64) -> (f64, bool) {
    let c = u.clamp(-limit, limit);
    (c, c != u)
}

#[cfg(test)]
mod tests;
