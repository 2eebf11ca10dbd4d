//! The `sea` command's library: the in-process harness, metrics, traces,
//! figures, experiments, tuning, benchmarks, the launcher and every role as
//! a subcommand (`cli`). `main.rs` only parses the
//! command line and dispatches here.

pub mod bench;
pub mod bench_faults;
pub mod bench_floor;
pub mod bench_ipc;
pub mod bench_pipeline;
pub mod bench_tracking;
pub mod bode;
pub mod cli;
pub mod experiment;
pub mod export;
pub mod faults;
pub mod fields;
pub mod harness;
pub mod host;
pub mod identify;
pub mod identify_run;
pub mod mcap_export;
pub mod metrics;
pub use sea_ipc::operator;
pub mod plots;
pub mod quality;
pub mod record;
pub mod recorded_run;
pub mod replay;
pub mod robot;
pub mod run;
pub mod sweep;
pub mod trace;
pub mod tune;
pub mod up;
