//! drive-io: the owner of the cycle. This crate holds the EtherCAT backend
//! ([`ethercat`]: bus, actuator, link and the CiA 402 master), the cycle
//! logic both backends share ([`stage`]) and the process loop ([`process`]).
//! The simulated plant is the `plant` crate; the software EtherCAT device
//! is the `ethercat-device` crate.

pub mod ethercat;
pub mod process;
pub mod stage;
