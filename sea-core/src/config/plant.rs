//! `[plant]`, `[plant.model]`, `[plant.encoder]`, `[plant.environment]`: the
//! simulated plant's true parameters, friction, sensing and contact.

use serde::{Deserialize, Serialize};

use super::checks::{below_nyquist, check, finite_ordered, non_negative, ordered, positive};
use crate::{ConfigError, NominalModel};

/// The simulated plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// True physical parameters (may differ from `nominal`).
    pub model: NominalModel,
    /// Motor Coulomb friction, N m.
    pub coulomb_nm: f64,
    /// Motor breakaway (static) friction, N m; `>= coulomb_nm`.
    pub breakaway_nm: f64,
    /// Stribeck velocity, rad/s.
    pub stribeck_velocity_rad_s: f64,
    /// Width of the tanh that replaces sign(q1'), rad/s.
    pub friction_smoothing_rad_s: f64,
    /// Total dead band in the spring, rad.
    pub backlash_rad: f64,
    /// Motor torque saturation, N m.
    pub tau_max_nm: f64,
    /// RK4 substeps per control sample.
    pub substeps: u32,
    /// Encoders and measurement noise.
    pub encoder: EncoderConfig,
    /// What the link touches.
    pub environment: EnvironmentConfig,
}

impl PlantConfig {
    /// Check the `plant.*` keys (model, encoder and environment included) at
    /// sample period `period_s`, s: the friction smoothing wide enough for a
    /// stable RK4 at these substeps, filters below Nyquist, the contacts ordered.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        validate_model("plant.model", &self.model)?;
        non_negative("plant.coulomb_nm", self.coulomb_nm)?;
        non_negative("plant.breakaway_nm", self.breakaway_nm)?;
        ordered("plant.coulomb_nm", self.coulomb_nm, "plant.breakaway_nm", self.breakaway_nm, true)?;
        positive("plant.stribeck_velocity_rad_s", self.stribeck_velocity_rad_s)?;
        positive("plant.friction_smoothing_rad_s", self.friction_smoothing_rad_s)?;
        // Explicit RK4 is stable on the friction's steepest slope (breakaway / eps) / m1
        // only while h * slope / m1 < 2.7 (the real-axis limit is 2.785).
        let h = period_s / self.substeps.max(1) as f64;
        let eps_min = h * self.breakaway_nm.max(self.coulomb_nm) / (2.7 * self.model.m1_kgm2);
        let eps = self.friction_smoothing_rad_s;
        check(
            "plant.friction_smoothing_rad_s",
            eps,
            eps >= eps_min,
            &format!(">= {eps_min:.4} rad/s for a stable RK4 at these substeps (or raise plant.substeps)"),
        )?;
        non_negative("plant.backlash_rad", self.backlash_rad)?;
        positive("plant.tau_max_nm", self.tau_max_nm)?;
        let s = self.substeps as f64;
        check("plant.substeps", s, (1.0..=1000.0).contains(&s), "an integer in 1..=1000")?;
        self.encoder.validate(period_s)?;
        self.environment.validate()
    }
}

/// Check a two-mass model under key prefix `prefix` (`nominal` or
/// `plant.model`): inertias and stiffness > 0, viscous friction >= 0.
pub(super) fn validate_model(prefix: &str, m: &NominalModel) -> Result<(), ConfigError> {
    positive(&format!("{prefix}.m1_kgm2"), m.m1_kgm2)?;
    positive(&format!("{prefix}.m2_kgm2"), m.m2_kgm2)?;
    positive(&format!("{prefix}.k_nm_per_rad"), m.k_nm_per_rad)?;
    non_negative(&format!("{prefix}.b1_nms_per_rad"), m.b1_nms_per_rad)?;
    non_negative(&format!("{prefix}.b2_nms_per_rad"), m.b2_nms_per_rad)
}

/// Encoders, noise and velocity estimation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Motor encoder resolution, counts per revolution (0 = ideal).
    pub motor_counts_per_rev: u32,
    /// Link encoder resolution, counts per revolution (0 = ideal).
    pub link_counts_per_rev: u32,
    /// Standard deviation of white noise added before quantisation, rad.
    pub noise_std_rad: f64,
    /// Cut-off of the low-pass on finite-difference velocities, Hz (0 = none).
    pub velocity_filter_hz: f64,
    /// Where velocities come from.
    pub velocity: VelocitySource,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl EncoderConfig {
    /// Check `plant.encoder.*` at sample period `period_s`, s: resolutions 0
    /// or >= 16 counts, noise >= 0, the velocity filter below Nyquist.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        for (key, counts) in [
            ("plant.encoder.motor_counts_per_rev", self.motor_counts_per_rev),
            ("plant.encoder.link_counts_per_rev", self.link_counts_per_rev),
        ] {
            let v = counts as f64;
            check(key, v, counts == 0 || counts >= 16, "0 (ideal) or >= 16")?;
        }
        non_negative("plant.encoder.noise_std_rad", self.noise_std_rad)?;
        below_nyquist("plant.encoder.velocity_filter_hz", self.velocity_filter_hz, period_s)
    }
}

/// How the simulated sensors produce velocities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VelocitySource {
    /// Backward difference of the measured angles, low-pass filtered (as a real drive).
    FilteredDifference,
    /// The true velocities (plus noise): an idealised sensor for verification.
    Exact,
}

/// Kind of link-side environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnvironmentKind {
    /// No contact.
    Free,
    /// Soft pad (sponge) then a stiff stop (metal), unilateral.
    SpongeMetal,
}

impl EnvironmentKind {
    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Free => "free",
            Self::SpongeMetal => "sponge-metal",
        }
    }
}

/// Link-side contact model: unilateral spring-dampers that push back on `q2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// Which environment.
    pub kind: EnvironmentKind,
    /// Link angle at which the sponge is touched, rad.
    pub sponge_q2_rad: f64,
    /// Sponge stiffness, N m/rad.
    pub sponge_stiffness_nm_per_rad: f64,
    /// Sponge damping, N m s/rad.
    pub sponge_damping_nms_per_rad: f64,
    /// Link angle at which the metal stop is touched, rad (> sponge).
    pub metal_q2_rad: f64,
    /// Metal stiffness, N m/rad.
    pub metal_stiffness_nm_per_rad: f64,
    /// Metal damping, N m s/rad.
    pub metal_damping_nms_per_rad: f64,
}

impl EnvironmentConfig {
    /// Check `plant.environment.*`: the sponge before the metal, stiffness
    /// and damping finite and >= 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        finite_ordered(
            "plant.environment.sponge_q2_rad",
            self.sponge_q2_rad,
            "plant.environment.metal_q2_rad",
            self.metal_q2_rad,
        )?;
        non_negative("plant.environment.sponge_stiffness_nm_per_rad", self.sponge_stiffness_nm_per_rad)?;
        non_negative("plant.environment.sponge_damping_nms_per_rad", self.sponge_damping_nms_per_rad)?;
        non_negative("plant.environment.metal_stiffness_nm_per_rad", self.metal_stiffness_nm_per_rad)?;
        non_negative("plant.environment.metal_damping_nms_per_rad", self.metal_damping_nms_per_rad)
    }
}
