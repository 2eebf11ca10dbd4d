//! The EtherCAT side of drive-io: a CiA 402 drive in cyclic synchronous
//! torque mode, driven through ethercrab ([`bus`]: bring-up and the cyclic
//! exchange; [`actuator`]: the drive stage's actuator; [`cia402`]: the
//! master's CiA 402 sequencer). The wire-level definitions both ends of the
//! wire share (object indices and process image, controlword/statusword,
//! frame transport) are the `ethercat-wire` crate; the other end, a software
//! EtherCAT device to test against, is the `ethercat-device` crate.

pub mod actuator;
pub mod bus;
pub mod cia402;
