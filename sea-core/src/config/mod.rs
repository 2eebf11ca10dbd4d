//! Configuration: TOML with `deny_unknown_fields`, layered as
//! built-in defaults (`config/default.toml`, `config/baselines.toml`) <- user
//! file <- `--set key=value` overrides, then validated as a whole.
//!
//! A [`Config`] can only be obtained through [`Config::load`] (or
//! [`Config::default`]), so every `Config` in the program has passed
//! [`Config::validate`].
//!
//! One module per section holds its schema and the checks of its keys
//! (`timing`, `observer`, `controller`, `plant`, `scenario`, `supervisor`,
//! `drive`, `stack`; every type is re-exported here); `layering` builds the
//! TOML table, `checks` has the small range checks they are written with.
//! Ranges other parts of the stack check too are in [`crate::limits`].

use serde::{Deserialize, Serialize};

use crate::msg::{Role, HORIZON_CAPACITY};
use crate::{ConfigError, NominalModel};

mod axes;
mod checks;
mod controller;
mod drive;
mod layering;
mod observer;
mod plant;
mod reference;
mod scenario;
mod stack;
mod supervisor;
mod timing;

pub use axes::{Axis, Robot, AXES_MAX};
pub use controller::{
    CascadeGains, ControllerConfig, ControllerKind, ExciteGains, Extrapolation, FeedbackState, GainDesign, PidGains,
    VdobGains,
};
pub use drive::{DriveBackend, DriveConfig, EthercatConfig, SafeState};
pub use observer::{ObserverConfig, ObserverKind, StateHold, ESO_RATIO_MAX};
pub use plant::{EncoderConfig, EnvironmentConfig, EnvironmentKind, PlantConfig, VelocitySource};
pub use reference::{OnSilence, ReferenceConfig};
pub use scenario::{ScenarioConfig, ScenarioName};
pub use stack::{RoleCpus, RolePriorities, StackConfig, WaitMode};
pub use supervisor::{Arm, ObserverLoss, SupervisorConfig, TripScope};
pub use timing::{whole_ns, TimingConfig};

/// The longest `controller.fit_window_cycles` (the extrapolation's fixed history);
/// defined in [`crate::limits`].
pub use crate::limits::FIT_WINDOW_MAX_CYCLES;
use crate::limits::FIT_WINDOW_MIN_CYCLES;

/// The built-in default configuration (`config/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../../config/default.toml");
/// The built-in baseline gains (`config/baselines.toml`, written by `sea tune`).
pub const BASELINES_TOML: &str = include_str!("../../../config/baselines.toml");

/// The whole configuration of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Sampling.
    pub timing: TimingConfig,
    /// The model observer and controller assume.
    pub nominal: NominalModel,
    /// Disturbance observer.
    pub observer: ObserverConfig,
    /// Force controller and baselines.
    pub controller: ControllerConfig,
    /// The simulated plant (true parameters, sensing, environment).
    pub plant: PlantConfig,
    /// The force reference.
    pub scenario: ScenarioConfig,
    /// References an application streams.
    pub reference: ReferenceConfig,
    /// Safety limits (latched trips, safe state = zero torque).
    pub supervisor: SupervisorConfig,
    /// The cycle owner's fallback and deadline.
    pub drive: DriveConfig,
    /// How the stages of the process stack wait for their inputs.
    pub stack: StackConfig,
}

impl Default for Config {
    /// The built-in defaults (always valid; a test proves it).
    fn default() -> Self {
        match Config::load(None, &[]) {
            Ok(c) => c,
            Err(e) => unreachable!("built-in config is invalid: {e}"),
        }
    }
}

impl Config {
    /// Build a validated config: defaults, then the user TOML text (if any),
    /// then `key=value` overrides (dotted keys, TOML values; bare words are strings).
    pub fn load(user_toml: Option<&str>, sets: &[String]) -> Result<Config, ConfigError> {
        let table = layering::layered(&[DEFAULT_TOML, BASELINES_TOML], user_toml, sets)?;
        if let Some(axes) = table.get("axis") {
            let axes = match axes.as_array().map_or(1, Vec::len) {
                1 => "1 axis".to_string(),
                n => format!("{n} axes"),
            };
            return Err(ConfigError::Parse(format!(
                "the config has {axes} ([[axis]]); this command runs one axis (`sea sim` runs every axis)"
            )));
        }
        Self::from_table(table)
    }

    /// Deserialise and validate a layered table.
    fn from_table(table: toml::Table) -> Result<Config, ConfigError> {
        let config: Config = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| ConfigError::Parse(format!("`{}`: {}", e.path(), e.inner())))?;
        config.validate()?;
        Ok(config)
    }

    /// This config with extra `key=value` overrides applied and re-validated.
    pub fn with_sets(&self, sets: &[String]) -> Result<Config, ConfigError> {
        let text = self.to_toml();
        Config::load(Some(&text), sets)
    }

    /// How many cycles `role` may be late or silent before it counts as hung:
    /// the controller is covered by drive-io's horizon, the observer by the
    /// controller's extrapolation, the supervisor by its lease; drive-io's
    /// silence trips beyond its own. None for the dashboard (nobody waits for it).
    pub fn budget_cycles(&self, role: Role) -> Option<u32> {
        let sv = &self.supervisor;
        match role {
            Role::Controller => Some(self.drive.command_budget_cycles),
            Role::Observer => Some(sv.observer_budget_cycles),
            Role::Supervisor => Some(sv.lease_cycles),
            Role::DriveIo => Some(sv.drive_io_budget_cycles),
            Role::Tui => None,
        }
    }

    /// The `--set` overrides that move this config to `rate_hz` with the same
    /// timing in seconds: the sample period, every `_cycles` budget and window
    /// scaled by the rate ratio (the command budget at most the horizon a
    /// command carries), the stack's waits (µs) as the same fractions of the
    /// period. Applied before a user's own overrides, which win.
    pub fn at_rate(&self, rate_hz: f64) -> Vec<String> {
        let ratio = rate_hz * self.timing.sample_period_s;
        let cycles = |n: u32| ((f64::from(n) * ratio).round() as u32).max(1);
        let us = |v: f64| v / ratio;
        let (sv, dr, ct, st) = (&self.supervisor, &self.drive, &self.controller, &self.stack);
        let cap = HORIZON_CAPACITY as u32;
        vec![
            format!("timing.sample_period_s={:e}", 1.0 / rate_hz),
            format!("drive.command_budget_cycles={}", cycles(dr.command_budget_cycles).min(cap)),
            format!("drive.ethercat.quick_stop_after_cycles={}", cycles(dr.ethercat.quick_stop_after_cycles)),
            format!("supervisor.stale_cycles={}", cycles(sv.stale_cycles)),
            format!("supervisor.lease_cycles={}", cycles(sv.lease_cycles)),
            format!("supervisor.drive_io_budget_cycles={}", cycles(sv.drive_io_budget_cycles)),
            format!("supervisor.observer_budget_cycles={}", cycles(sv.observer_budget_cycles)),
            format!("supervisor.miss_streak_max={}", cycles(sv.miss_streak_max)),
            format!("supervisor.arm_cycles={}", cycles(sv.arm_cycles)),
            format!("controller.extrapolation_cycles={}", cycles(ct.extrapolation_cycles)),
            format!(
                "controller.fit_window_cycles={}",
                cycles(ct.fit_window_cycles).clamp(FIT_WINDOW_MIN_CYCLES, FIT_WINDOW_MAX_CYCLES)
            ),
            format!("stack.wake_lead_us={:e}", us(st.wake_lead_us)),
            format!("stack.spin_us={:e}", us(st.spin_us)),
            format!("stack.drive_spin_us={:e}", us(st.drive_spin_us)),
            format!("stack.prediction_wait_us={:e}", us(st.prediction_wait_us)),
        ]
    }

    /// The full config as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Check every value against its allowed range: each section's own
    /// checks (those that depend on the sample period at
    /// `timing.sample_period_s`) and, between them, the check across two
    /// sections (the command budget against the miss streak). The order is
    /// fixed: the first failure is the error.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.timing.validate()?;
        let t = self.timing.sample_period_s;
        // Both models first (so the first error of a config is where it always
        // was); `plant.validate` checks its model again, to be complete on its own.
        plant::validate_model("nominal", &self.nominal)?;
        plant::validate_model("plant.model", &self.plant.model)?;
        self.observer.validate(t)?;
        self.controller.validate(t)?;
        self.plant.validate(t)?;
        self.supervisor.validate()?;
        // Across sections: a stall within the command budget must not trip the miss streak.
        checks::ordered(
            "drive.command_budget_cycles",
            f64::from(self.drive.command_budget_cycles),
            "supervisor.miss_streak_max",
            f64::from(self.supervisor.miss_streak_max),
            false,
        )?;
        self.drive.validate(t)?;
        self.stack.validate()?;
        self.scenario.validate(t)?;
        self.reference.validate(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_defaults_are_valid_and_match_the_paper() {
        let c = Config::default();
        assert_eq!(c.nominal, NominalModel::default());
        assert_eq!(c.plant.model, NominalModel::default());
        assert_eq!(c.timing.sample_period_s, 0.0005);
        assert_eq!(c.controller.poles_rad_s, [-75.0, -75.0, -100.0, -100.0]);
    }

    #[test]
    fn at_rate_keeps_the_timing_in_seconds() {
        let c = Config::default();
        // At its own rate it changes nothing.
        assert_eq!(c.with_sets(&c.at_rate(2000.0)).unwrap().to_toml(), c.to_toml());
        let fast = c.with_sets(&c.at_rate(4000.0)).unwrap();
        assert_eq!(fast.timing.sample_period_s, 0.00025);
        assert_eq!(fast.supervisor.lease_cycles, 2 * c.supervisor.lease_cycles);
        assert_eq!(fast.supervisor.drive_io_budget_cycles, 2 * c.supervisor.drive_io_budget_cycles);
        assert_eq!(fast.stack.spin_us, c.stack.spin_us / 2.0);
        // The command budget cannot exceed the horizon a command carries.
        assert_eq!(fast.drive.command_budget_cycles, crate::msg::HORIZON_CAPACITY as u32);
        let slow = c.with_sets(&c.at_rate(1000.0)).unwrap();
        assert_eq!(slow.drive.command_budget_cycles, c.drive.command_budget_cycles / 2);
        assert!(c.with_sets(&c.at_rate(8000.0)).is_ok(), "valid at 8 kHz too");
    }

    #[test]
    fn round_trip_through_toml() {
        let c = Config::default();
        assert_eq!(Config::load(Some(&c.to_toml()), &[]).unwrap(), c);
    }
}
