//! The software EtherCAT device: the other end of the wire from drive-io's
//! EtherCAT master. A CiA 402 drive in cyclic synchronous torque mode with
//! the simulated plant behind it: the ESC datagram engine ([`esc`]), the SII
//! EEPROM, AL state machine and distributed clock ([`esc_device`]), the CoE
//! mailbox, SDO server and object dictionary ([`coe`]), the drive side of
//! CiA 402 ([`cia402_drive`]), the device with fault injection
//! ([`soft_drive`]) and the server that answers frames on a network
//! interface ([`device_server`], `sea ethercat-device`).
//!
//! It shares only the wire-level definitions with the master (the
//! `ethercat-wire` crate: object indices, process image,
//! controlword/statusword, frame transport); drive-io is a dev-dependency,
//! for the tests against its master.

pub mod cia402_drive;
pub mod coe;
pub mod device_server;
pub mod esc;
pub mod esc_device;
pub mod soft_drive;
