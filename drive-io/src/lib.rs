//! drive-io: the owner of the cycle. This crate holds the simulated plant
//! backend (a pure library: no clock, no I/O); the process loop around it
//! comes with the multi-process stack.

pub mod ethercat;
pub mod plant;
pub mod process;
pub mod sensing;
pub mod stage;

pub use plant::{Applied, PlantFault, SimPlant};
