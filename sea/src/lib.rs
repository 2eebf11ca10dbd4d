//! The `sea` command's library: every role of the stack as a subcommand
//! ([`cli`]; `main.rs` only parses the command line and dispatches here)
//! and the lab around it, in folders:
//!
//! - [`sim`]: the in-process harness (one axis, a robot), metrics, traces, figures;
//! - [`record`]: the record format, the recorder, export (trace, MCAP) and replay;
//! - [`stack`]: the launcher (`sea up`), recorded runs of the stack, fault injection;
//! - [`lab`]: identification, Bode, sweeps, tuning, the scorecard, experiments;
//! - [`bench`]: the benchmarks;
//! - [`host`]: the machine as measured (CPU steal, what it allows) and `sea doctor`;
//! - [`cli`]: one module per subcommand.

pub mod bench;
pub mod cli;
pub mod host;
pub mod lab;
pub mod record;
pub mod sim;
pub mod stack;

pub use sea_ipc::operator;
