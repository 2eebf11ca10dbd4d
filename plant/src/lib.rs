//! The simulated two-mass SEA plant (a pure library: no clock, no I/O, no
//! allocation per step) and its sensing (encoders, noise, velocity
//! estimates). drive-io's sim backend, the software EtherCAT device and the
//! in-process harness all run this one plant.

mod piecewise;
pub mod sensing;
pub mod sim;

pub use sim::{Applied, PlantFault, SimPlant};
