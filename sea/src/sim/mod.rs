//! The in-process simulation: the closed loop of one axis and of a robot
//! (the same stages the processes run, no IPC), its metrics, the trace
//! file, the figures, `sea sim`'s run written to a directory, and a
//! reference stream read from a CSV file (`references`).

pub mod harness;
pub mod metrics;
pub(crate) mod plots;
pub mod references;
pub mod robot;
pub mod run;
pub mod trace;
