//! The EtherCAT side of drive-io: a CiA 402 drive in cyclic synchronous
//! torque mode, driven through ethercrab. The wire-level definitions both
//! ends of the wire share live here too ([`objects`]: the object indices and
//! the process image; [`cia402`]: controlword/statusword; [`link`]: raw and
//! in-process frame transport); the other end, a software EtherCAT device
//! to test against, is the `ethercat-device` crate.

pub mod actuator;
pub mod bus;
pub mod cia402;
pub mod link;
pub mod objects;
