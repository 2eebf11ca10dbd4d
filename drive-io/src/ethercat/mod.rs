//! The EtherCAT side of drive-io: a CiA 402 drive in cyclic synchronous
//! torque mode, driven through ethercrab, and a software EtherCAT device to
//! test it against (the ESC registers, SII, AL states, CoE mailbox,
//! distributed clocks and process data of a drive with the simulated plant
//! behind it).

pub mod actuator;
pub mod bus;
pub mod cia402;
pub mod coe;
pub mod device_server;
pub mod esc;
pub mod esc_device;
pub mod link;
pub mod objects;
pub mod soft_drive;
