//! drive-io: the owner of the cycle. This crate holds the simulated plant
//! (a pure library: no clock, no I/O), the EtherCAT backend and the software
//! EtherCAT device ([`ethercat`]), the cycle logic both backends share
//! ([`stage`]) and the process loop ([`process`]).

pub mod ethercat;
pub mod plant;
pub mod process;
pub mod sensing;
pub mod stage;

pub use plant::{Applied, PlantFault, SimPlant};
