//! The CoE side of the software EtherCAT device: the mailbox plumbing
//! (request in the SM0 area, response in the SM1 area, status bit 3 of
//! 0x080D while a response waits), an SDO server (expedited download and
//! upload, normal upload for objects longer than 4 bytes, aborts) and the
//! object dictionary of a CiA 402 drive in cyclic synchronous torque mode,
//! including the sync-manager communication types (0x1C00) and the PDO
//! mapping (0x16xx / 0x1Axx) and assignment (0x1C12 / 0x1C13) objects.
//! Pure. Byte layouts as in `docs/ethercrab-init-notes.md` section 3; never
//! sends an Emergency (ethercrab panics on one) and never needs a segmented
//! upload (every object fits the read mailbox).
//!
//! The modules, as ethercrab keeps its CoE client: `abort` (the SDO abort
//! codes), `dictionary` (the objects and their values), `pdo` (PDO mapping
//! and assignment), `sdo` (the SDO server) and `mailbox` (the sync-manager
//! buffers); what they make public is re-exported here.

mod abort;
mod dictionary;
mod mailbox;
mod pdo;
mod sdo;

pub use abort::SdoAbort;
pub use dictionary::{Dictionary, DriveObjects, Identity, DEVICE_TYPE, SM_COMM_TYPES};
pub use mailbox::{Mailbox, MAILBOX_HEADER};
pub use pdo::{mappable, Direction, Pdo, MAX_PDO_BYTES, MAX_PDO_ENTRIES};

#[cfg(test)]
mod tests;
