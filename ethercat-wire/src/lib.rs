//! ethercat-wire: what both ends of the EtherCAT wire agree on, and nothing
//! else. The master (drive-io's `ethercat` module, ethercrab) and the
//! software device (the `ethercat-device` crate) both build on it; neither
//! depends on the other.
//!
//! - [`objects`]: the CiA 301 / CiA 402 object indices, the PDO entries
//!   (`index:sub` and bit width, the 32-bit mapping value) and the process
//!   image of cyclic synchronous torque, packed and unpacked little endian;
//! - [`cia402`]: the controlword (0x6040) commands, the statusword (0x6041)
//!   states and the mode of operation (0x6060); the master's sequencing and
//!   the drive's state machine stay with their ends;
//! - [`link`]: whole Ethernet frames with the EtherCAT ethertype moved by a
//!   [`link::Transport`], over a raw `AF_PACKET` socket ([`link::RawLink`],
//!   the one part that does I/O) or in process ([`link::InProcess`]).
//!
//! [`objects`] and [`cia402`] are pure: no clock, no I/O, no allocation
//! beyond building a [`objects::ProcessImage`].

pub mod cia402;
pub mod link;
pub mod objects;
