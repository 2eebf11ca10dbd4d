//! `[reference]`: references an application streams (the `sea/reference`
//! topic): the prefilter that makes F_des' and F_des'' from them, how long
//! one stays valid and what the axis does when its application falls
//! silent, the gentle hold, and the soft limits a reference is held to
//! (the supervisor's hard limits still trip beyond them).

use serde::{Deserialize, Serialize};

use super::checks::{below_nyquist, check, finite_ordered, non_negative, ordered, positive};
use crate::ConfigError;

/// The longest validity a reference may ask for, ms (`timeout_max_ms` at most).
const TIMEOUT_CEILING_MS: f64 = 10_000.0;

/// What an axis does when the application that owns it falls silent
/// (its newest reference is older than its validity).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnSilence {
    /// Impedance about the link where it is, with the hold gains.
    Hold,
    /// F_des ramps to zero through the prefilter.
    ZeroForce,
    /// Torque off (drive-io's safe state on the axis).
    Disable,
}

impl OnSilence {
    /// What the axis does now, for the log line ("application `gait` silent for 53 ms: holding").
    pub fn doing(self) -> &'static str {
        match self {
            OnSilence::Hold => "holding",
            OnSilence::ZeroForce => "ramping to zero force",
            OnSilence::Disable => "torque off",
        }
    }
}

/// Streamed references.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceConfig {
    /// Bandwidth of the prefilter (a third-order critically damped
    /// state-variable filter) that shapes a streamed F_des and makes its
    /// first two derivatives, Hz. Its delay is 3 / (2 pi f).
    pub prefilter_hz: f64,
    /// A reference's validity when it gives none, ms.
    pub timeout_ms: f64,
    /// The longest validity a reference may ask for, ms.
    pub timeout_max_ms: f64,
    /// What the axis does when its application falls silent.
    pub on_silence: OnSilence,
    /// Hold: stiffness about the link's angle at the switch, N m/rad.
    pub hold_k_nm_per_rad: f64,
    /// Hold: damping, N m s/rad.
    pub hold_d_nms_per_rad: f64,
    /// Soft limit: the lowest link angle a reference may push the link to,
    /// rad (a virtual wall pushes back beyond it).
    pub link_min_rad: f64,
    /// Soft limit: the highest link angle, rad.
    pub link_max_rad: f64,
    /// Soft limit: the largest |q2'_des| an impedance reference may ask, rad/s.
    pub link_speed_max_rad_s: f64,
    /// Soft limit: |F_des| is clamped to this, N m.
    pub force_max_nm: f64,
    /// The largest stiffness K a reference may ask, N m/rad.
    pub k_max_nm_per_rad: f64,
    /// The largest damping D a reference may ask, N m s/rad.
    pub d_max_nms_per_rad: f64,
    /// The virtual walls' stiffness beyond the soft link range, N m/rad.
    pub wall_k_nm_per_rad: f64,
}

impl ReferenceConfig {
    /// Check the `reference.*` keys (the prefilter below Nyquist at `period_s`).
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        positive("reference.prefilter_hz", self.prefilter_hz)?;
        below_nyquist("reference.prefilter_hz", self.prefilter_hz, period_s)?;
        let ceiling = format!("> 0 and <= {TIMEOUT_CEILING_MS} ms");
        let ok = |v: f64| v > 0.0 && v <= TIMEOUT_CEILING_MS;
        check("reference.timeout_max_ms", self.timeout_max_ms, ok(self.timeout_max_ms), &ceiling)?;
        positive("reference.timeout_ms", self.timeout_ms)?;
        ordered("reference.timeout_ms", self.timeout_ms, "reference.timeout_max_ms", self.timeout_max_ms, true)?;
        non_negative("reference.hold_k_nm_per_rad", self.hold_k_nm_per_rad)?;
        non_negative("reference.hold_d_nms_per_rad", self.hold_d_nms_per_rad)?;
        finite_ordered("reference.link_min_rad", self.link_min_rad, "reference.link_max_rad", self.link_max_rad)?;
        positive("reference.link_speed_max_rad_s", self.link_speed_max_rad_s)?;
        positive("reference.force_max_nm", self.force_max_nm)?;
        positive("reference.k_max_nm_per_rad", self.k_max_nm_per_rad)?;
        positive("reference.d_max_nms_per_rad", self.d_max_nms_per_rad)?;
        ordered(
            "reference.hold_k_nm_per_rad",
            self.hold_k_nm_per_rad,
            "reference.k_max_nm_per_rad",
            self.k_max_nm_per_rad,
            true,
        )?;
        ordered(
            "reference.hold_d_nms_per_rad",
            self.hold_d_nms_per_rad,
            "reference.d_max_nms_per_rad",
            self.d_max_nms_per_rad,
            true,
        )?;
        non_negative("reference.wall_k_nm_per_rad", self.wall_k_nm_per_rad)
    }
}
