//! Records of the stack's runs: the record file format ([`format`]), the
//! recorder `sea up` writes them with (`recorder`), and what reads them:
//! the export to the harness's trace ([`export`]) and to MCAP (`mcap`),
//! the flattened fields of a message (`fields`) and `sea replay`
//! ([`replay`]), and the trips of a run ([`trips`]).

pub mod export;
pub(crate) mod fields;
pub mod format;
pub(crate) mod mcap;
pub(crate) mod recorder;
pub mod replay;
pub mod trips;

pub use format::{parse, read, visit, Damage, Frame, Header, Record, RecordError, RecordWriter};
pub(crate) use recorder::{record_paths, Recorder};
