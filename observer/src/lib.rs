//! Disturbance observers of the SEA (docs/design/control.md section 2): they
//! estimate `dis`, `dis'` and `dis''` in all four channels of
//! `x' = A x + B u - dis` from the measured state and the applied torque.
//!
//! - [`dob`]: the second-order state-space DOb, from the measured state.
//! - [`eso`]: the extended-state observer, from the measured angles only.
//! - [`split`]: the split-phase form both share (predict early, complete
//!   with the measured state), the stack's critical path.
//! - [`Observer`]: the one the config asks for, behind one interface;
//!   [`stage`] and [`process`] run it in the stack.

use sea_core::config::{ObserverConfig, ObserverKind};
use sea_core::{Estimate, NominalModel, State};
use thiserror::Error;

pub mod dob;
pub mod eso;
pub mod process;
pub mod split;
pub mod stage;

pub use dob::DisturbanceObserver;
pub use eso::ExtendedStateObserver;
pub use split::{Completion, Prediction};

/// Why the observer refused an input or a setting.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ObserverError {
    /// Bandwidth not finite, `<= 0`, or above the configured maximum.
    #[error("DOb bandwidth {value} rad/s is out of range: must be > 0 and <= {max} rad/s")]
    Bandwidth {
        /// Requested bandwidth, rad/s.
        value: f64,
        /// Largest allowed bandwidth, rad/s.
        max: f64,
    },
    /// A state or torque sample is not finite; the observer state is unchanged.
    #[error("non-finite observer input (state or torque)")]
    NonFinite,
}

/// The observer the config asks for (`observer.kind`), behind one interface.
// One per process, built once and never moved in a cycle: the size gap costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Observer {
    /// The seed's DOb.
    Dob(DisturbanceObserver),
    /// The position-only extended-state observer.
    Eso(ExtendedStateObserver),
}

/// Call the same method on either observer.
macro_rules! either {
    ($self:expr, $o:ident => $e:expr) => {
        match $self {
            Observer::Dob($o) => $e,
            Observer::Eso($o) => $e,
        }
    };
}

impl Observer {
    /// The configured observer for `model` sampled at `period_s`, seeded at rest.
    pub fn new(model: &NominalModel, period_s: f64, config: &ObserverConfig) -> Result<Self, ObserverError> {
        Ok(match config.kind {
            ObserverKind::Dob => Observer::Dob(DisturbanceObserver::new(model, period_s, config)?),
            ObserverKind::Eso => Observer::Eso(ExtendedStateObserver::new(model, period_s, config)?),
        })
    }

    /// The split form's `M` and `N` of the configured observer at bandwidth
    /// `g` for this model and period (what a process without the observer's
    /// state needs to complete its predictions).
    pub fn completion_at(
        model: &NominalModel,
        period_s: f64,
        config: &ObserverConfig,
        g: f64,
    ) -> Result<Completion, ObserverError> {
        let config = ObserverConfig { bandwidth_rad_s: g, ..config.clone() };
        Ok(Self::new(model, period_s, &config)?.completion())
    }

    /// Current bandwidth g, rad/s.
    pub fn bandwidth_rad_s(&self) -> f64 {
        either!(self, o => o.bandwidth_rad_s())
    }

    /// The latest estimate.
    pub fn estimate(&self) -> &Estimate {
        either!(self, o => o.estimate())
    }

    /// Re-seed at the measured state with zero disturbance estimates.
    pub fn reset(&mut self, x: &State) {
        either!(self, o => o.reset(x))
    }

    /// Change the bandwidth bumplessly.
    pub fn set_bandwidth(&mut self, g: f64) -> Result<(), ObserverError> {
        either!(self, o => o.set_bandwidth(g))
    }

    /// Advance one sample (the sequential update).
    pub fn update(&mut self, x: &State, u_prev_nm: f64) -> Result<&Estimate, ObserverError> {
        either!(self, o => o.update(x, u_prev_nm))
    }

    /// Phase one of the split form.
    pub fn predict(&mut self, u_assumed_nm: f64) -> Result<Prediction, ObserverError> {
        either!(self, o => o.predict(u_assumed_nm))
    }

    /// Phase two of the split form.
    pub fn complete(&mut self, x: &State, u_applied_nm: f64) -> Result<&Estimate, ObserverError> {
        either!(self, o => o.complete(x, u_applied_nm))
    }

    /// `M` and `N` of the split form at the current bandwidth.
    pub fn completion(&self) -> Completion {
        either!(self, o => o.completion())
    }

    /// Spectral radius of the estimate-error dynamics over one sample.
    pub fn error_dynamics_radius(&self) -> f64 {
        either!(self, o => o.error_dynamics_radius())
    }
}
