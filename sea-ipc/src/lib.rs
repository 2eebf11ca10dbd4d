//! Process plumbing shared by every SEA process: the iceoryx2 services of a
//! stack (all under one prefix), the monotonic cycle clock with absolute
//! deadlines, the real-time setup, a termination flag and a latency
//! histogram. The algorithms never see any of it.

pub mod clock;
pub mod histogram;
pub mod iox_log;
pub mod log;
pub mod operator;
pub mod process;
pub mod rt;
pub mod services;
pub mod status;
pub mod stop;
pub mod wait;

pub use services::{IpcError, Stack};
