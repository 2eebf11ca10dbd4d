//! Shared contract of the SEA force-control stack.
//!
//! # Units
//! Everything is SI. Field names carry their unit: `_rad`, `_rad_s` (rad/s),
//! `_nm` (newton-metre, N m — never nanometre), `_kgm2` (kg m^2), `_s`, `_hz`.
//! Scenario levels are quoted in mN m in the documentation but stored in N m.
//!
//! # Sign conventions (the only place they are written down)
//! - State `x = [q1, q1', q2, q2']`: motor angle, motor velocity, link angle,
//!   link velocity, all positive in the same direction of rotation.
//! - Input `u` (N m) is the motor torque; positive `u` accelerates `q1` positively.
//! - Spring torque `F_spring = k (q1 - q2)`: positive when the motor leads the link.
//!   It is the force-control output.
//! - Disturbances are **subtracted**: `m1 q1'' + b1 q1' = u - F_spring - d1`,
//!   `m2 q2'' + b2 q2' = F_spring - d2`, i.e. `x' = A x + B u - dis` with
//!   `dis = [0, d1/m1, 0, d2/m2]`.
//! - An environment in contact with the link pushes back with a torque
//!   `F_ext >= 0` that enters as part of `d2` (positive `d2` opposes positive `q2`).

pub mod config;
pub mod discretize;
pub mod error;
pub mod filter;
pub mod limits;
pub mod model;
pub mod msg;
pub mod poles;
pub mod request;
pub mod scenario;
pub mod topic;

pub use config::Config;
pub use error::{ConfigError, ModelError};
pub use model::{Estimate, ForceRef, NominalModel, State};
