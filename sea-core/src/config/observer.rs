//! `[observer]`: the disturbance observer's form and bandwidth, its ceiling
//! `g T` and the state hold of its discretisation.

use serde::{Deserialize, Serialize};

use super::checks::check;
use crate::limits::{self, MAX_GT_CEILING};
use crate::ConfigError;

/// How the measured state enters the exact discretisation of the observer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StateHold {
    /// Held constant at the start-of-sample value.
    Zoh,
    /// Linear between consecutive samples.
    Foh,
    /// The nominal model, driven by the held torque and the current
    /// disturbance estimates, reconstructs x between samples; a linear
    /// correction makes it end on the measured sample. Exact when the model
    /// and the estimates are.
    Model,
}

/// Largest `observer.eso_velocity_ratio`.
pub const ESO_RATIO_MAX: f64 = 10.0;

/// Which disturbance observer runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObserverKind {
    /// The seed's second-order DOb (docs/design/control.md section 2): measured angles
    /// and velocities in, `dis^, dis^', dis^''` of all four channels out
    /// (triple pole at -g).
    Dob,
    /// An extended-state observer from the measured angles only: velocities
    /// and the torque disturbances `d1, d2` with two derivatives each; per
    /// joint three estimate-error poles at -g and two at
    /// `-eso_velocity_ratio g` (its velocities also feed the state feedback).
    Eso,
}

impl ObserverKind {
    /// The config's name.
    pub fn name(self) -> &'static str {
        match self {
            ObserverKind::Dob => "dob",
            ObserverKind::Eso => "eso",
        }
    }
}

/// Disturbance-observer settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverConfig {
    /// Which observer.
    pub kind: ObserverKind,
    /// Observer bandwidth g, rad/s (the DOb's triple pole at -g; the ESO's three disturbance poles per joint).
    pub bandwidth_rad_s: f64,
    /// Largest allowed `g T`.
    pub max_gt: f64,
    /// The ESO's angle and velocity poles sit at `-eso_velocity_ratio g`
    /// (two per joint), its three disturbance poles at `-g`.
    pub eso_velocity_ratio: f64,
    /// State hold used in the DOb's discretisation (the ESO holds its
    /// measured angles linearly between samples, as `foh`).
    pub state_hold: StateHold,
}

impl ObserverConfig {
    /// Largest bandwidth allowed at sample period `period_s`, rad/s
    /// ([`limits::dob_bandwidth_max_rad_s`] of `max_gt`).
    pub fn max_bandwidth_rad_s(&self, period_s: f64) -> f64 {
        limits::dob_bandwidth_max_rad_s(self.max_gt, period_s)
    }

    /// Check the `observer.*` keys at sample period `period_s`, s: `max_gt`
    /// in (0, [`MAX_GT_CEILING`]], the bandwidth in (0, max_gt / T] rad/s.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        let gt = self.max_gt;
        check("observer.max_gt", gt, gt > 0.0 && gt <= MAX_GT_CEILING, &format!("> 0 and <= {MAX_GT_CEILING}"))?;
        let gmax = self.max_bandwidth_rad_s(period_s);
        let g = self.bandwidth_rad_s;
        check(
            "observer.bandwidth_rad_s",
            g,
            limits::dob_bandwidth_ok(g, gmax),
            &format!("> 0 and <= {gmax} rad/s (observer.max_gt / T)"),
        )?;
        let r = self.eso_velocity_ratio;
        // At least 1: the slowest poles are the disturbance's, at -g (settling time, max_gt).
        check(
            "observer.eso_velocity_ratio",
            r,
            (1.0..=ESO_RATIO_MAX).contains(&r),
            &format!(">= 1 and <= {ESO_RATIO_MAX}"),
        )
    }
}
