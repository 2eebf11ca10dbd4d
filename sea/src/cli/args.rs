//! What several subcommands share: the config file and `--set` overrides,
//! the closed-loop flags that map onto config keys, and the usage error
//! (exit code 2).

use std::path::PathBuf;

use clap::builder::TypedValueParser;
use clap::Args;
use sea_core::config::Robot;
use sea_core::{Config, ConfigError};
use sea_ipc::process::ClockMode;

/// Config file and overrides shared by every subcommand.
#[derive(Debug, Args, Clone, Default)]
pub struct ConfigArgs {
    /// A TOML file whose keys override the built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. `--set plant.model.m2_kgm2=6e-6` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// Flags of a closed-loop run that map onto config keys.
#[derive(Debug, Args, Clone, Default)]
pub struct LoopArgs {
    /// Force reference: steps, sine-1hz, sine-5hz or chirp (`scenario.name`).
    #[arg(long, value_name = "NAME")]
    pub scenario: Option<String>,
    /// Controller: dfdob, pid, cascade or vdob (`controller.kind`).
    #[arg(long, value_name = "NAME")]
    pub controller: Option<String>,
    /// DOb bandwidth g, rad/s (`observer.bandwidth_rad_s`).
    #[arg(long, value_name = "G", allow_hyphen_values = true)]
    pub dob_bandwidth: Option<f64>,
    /// Closed-loop poles, rad/s (`controller.poles_rad_s`), e.g. `--poles=-120,-120,-125,-125`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub poles: Option<Vec<f64>>,
    /// Simulated time, s (`scenario.duration_s`; default: the scenario's natural length).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Config file and overrides.
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// The parser of `--clock`: the names of [`ClockMode`] (listed in the help
/// and in the error for any other name).
pub fn clock_parser() -> impl TypedValueParser<Value = ClockMode> {
    clap::builder::PossibleValuesParser::new(ClockMode::ALL.map(ClockMode::name))
        .try_map(|name| name.parse::<ClockMode>())
}

/// Input the user got wrong (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// `v` as a TOML value (for a `--set` line).
pub fn toml_value(v: impl Into<toml::Value>) -> String {
    v.into().to_string()
}

/// The `--set` line of a pole set.
pub fn poles_set(poles: &[f64]) -> String {
    let arr: Vec<toml::Value> = poles.iter().map(|&p| toml::Value::Float(p)).collect();
    format!("controller.poles_rad_s={}", toml_value(arr))
}

/// drive-io's backend on the command line (`sea up`, `sea identify`).
#[derive(Debug, Clone, Default, Args)]
pub struct BackendArgs {
    /// drive-io's backend (sets `drive.backend`): the simulated plant or an EtherCAT drive.
    #[arg(long, value_enum, value_name = "BACKEND")]
    pub backend: Option<Backend>,
    /// The EtherCAT interface (sets `drive.ethercat.interface`).
    #[arg(long, value_name = "IF")]
    pub interface: Option<String>,
}

/// A drive-io backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The simulated plant.
    Sim,
    /// A CiA 402 drive on EtherCAT (`[drive.ethercat]`).
    Ethercat,
}

impl BackendArgs {
    /// The `--set`s the flags stand for.
    pub fn sets(&self) -> Vec<String> {
        let mut sets = Vec::new();
        if let Some(b) = self.backend {
            let backend = match b {
                Backend::Sim => sea_core::config::DriveBackend::Sim,
                Backend::Ethercat => sea_core::config::DriveBackend::Ethercat,
            };
            sets.push(format!("drive.backend={}", toml_value(backend.name())));
        }
        if let Some(i) = &self.interface {
            sets.push(format!("drive.ethercat.interface={}", toml_value(i.as_str())));
        }
        sets
    }
}

impl ConfigArgs {
    /// Load the defaults, the file and the overrides (plus `extra` overrides) into a validated config.
    pub fn load(&self, extra: &[String]) -> anyhow::Result<Config> {
        let (text, sets) = self.inputs(extra)?;
        Config::load(text.as_deref(), &sets).map_err(|e| self.explain(e))
    }

    /// The same for every axis of the config (`[[axis]]`; a plain config is one axis).
    pub fn load_robot(&self, extra: &[String]) -> anyhow::Result<Robot> {
        let (text, sets) = self.inputs(extra)?;
        Robot::load(text.as_deref(), &sets).map_err(|e| self.explain(e))
    }

    /// The file's text (if any) and every override.
    fn inputs(&self, extra: &[String]) -> anyhow::Result<(Option<String>, Vec<String>)> {
        let text = match &self.config {
            Some(path) => Some(
                std::fs::read_to_string(path)
                    .map_err(|e| UsageError(format!("cannot read config file {}: {e}", path.display())))?,
            ),
            None => None,
        };
        let mut sets = self.sets.clone();
        sets.extend_from_slice(extra);
        Ok((text, sets))
    }

    /// A parse error of the user's file is a usage error naming the file.
    fn explain(&self, e: ConfigError) -> anyhow::Error {
        match (&self.config, e) {
            (Some(path), ConfigError::Parse(m)) => UsageError(format!("config file {}: {m}", path.display())).into(),
            (_, e) => anyhow::Error::new(e),
        }
    }
}

impl LoopArgs {
    /// The config these flags describe.
    pub fn load(&self) -> anyhow::Result<Config> {
        self.config.load(&self.sets()?)
    }

    /// Every axis these flags describe (the flags apply to the top level, so to every axis that does not override them).
    pub fn load_robot(&self) -> anyhow::Result<Robot> {
        self.config.load_robot(&self.sets()?)
    }

    /// The `--set`s the flags stand for.
    fn sets(&self) -> anyhow::Result<Vec<String>> {
        let mut extra = Vec::new();
        if let Some(s) = &self.scenario {
            extra.push(format!("scenario.name={}", toml_value(s.as_str())));
        }
        if let Some(c) = &self.controller {
            extra.push(format!("controller.kind={}", toml_value(c.as_str())));
        }
        if let Some(g) = self.dob_bandwidth {
            extra.push(format!("observer.bandwidth_rad_s={}", toml_value(g)));
        }
        if let Some(p) = &self.poles {
            extra.push(poles_set(p));
        }
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(UsageError(format!("--duration {d}: must be a finite number of seconds > 0")).into());
            }
            extra.push(format!("scenario.duration_s={}", toml_value(d)));
        }
        Ok(extra)
    }
}
