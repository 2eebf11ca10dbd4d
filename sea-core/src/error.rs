//! Error types of the shared contract.

use thiserror::Error;

/// A configuration that cannot be used. Every variant names the key.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    /// The TOML text does not parse, or a key/type is wrong.
    #[error("config: {0}")]
    Parse(String),
    /// A `--set key=value` override is malformed or names no key.
    #[error("--set {assignment}: {reason}")]
    Set {
        /// The assignment as given.
        assignment: String,
        /// Why it was refused.
        reason: String,
    },
    /// A numeric value is outside its allowed range (or not finite).
    #[error("config key `{key}` = {value} is out of range: must be {allowed}")]
    OutOfRange {
        /// Dotted key path, e.g. `plant.m2_kgm2`.
        key: String,
        /// The offending value, as written.
        value: String,
        /// Human-readable allowed range.
        allowed: String,
    },
    /// Two values that must be ordered are not.
    #[error("config keys `{low}` = {low_value} and `{high}` = {high_value} are out of order: need {low} < {high}")]
    Order {
        /// Key that must be the smaller.
        low: String,
        /// Its value.
        low_value: f64,
        /// Key that must be the larger.
        high: String,
        /// Its value.
        high_value: f64,
    },
    /// What is wrong in one axis's config (`[[axis]]`).
    #[error("axis `{name}`: {source}")]
    Axis {
        /// The axis's name.
        name: String,
        /// What is wrong.
        source: Box<ConfigError>,
    },
}

/// A model or design computation that failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The pair (A, B) is not controllable to working precision.
    #[error("the model is not controllable (controllability matrix is singular)")]
    NotControllable,
    /// A requested pole is not finite or not in the open left half-plane.
    #[error("pole {0} rad/s is not stable: poles must be finite and < 0")]
    UnstablePole(f64),
    /// A matrix that must be invertible is singular.
    #[error("singular matrix in {0}")]
    Singular(&'static str),
    /// A bandwidth is not usable.
    #[error("bandwidth {value} rad/s is out of range: must be > 0 and <= {max} rad/s")]
    Bandwidth {
        /// Requested value, rad/s.
        value: f64,
        /// Largest allowed value, rad/s.
        max: f64,
    },
}
