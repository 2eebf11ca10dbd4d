//! The record file: every message of a run, framed, with a header holding
//! the full config. The only module that knows the encoding (bincode 2).
//!
//! Layout: the 8-byte magic `SEAREC01`, then frames of `[u32 little-endian
//! length][bincode payload]`; the first frame is the [`Header`], every other
//! one a [`Frame`]. A torn last frame (a killed recorder) is reported, and
//! the frames before it are kept.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

/// File magic and format version.
pub const MAGIC: &[u8; 8] = b"SEAREC01";

/// First frame of a record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Message contract version of the writer.
    pub contract_version: u32,
    /// Stack prefix.
    pub prefix: String,
    /// Clock mode ("realtime" or "lockstep").
    pub clock: String,
    /// The full validated config, TOML.
    pub config_toml: String,
}

pub use sea_core::topic::Frame;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_little_endian().with_fixed_int_encoding()
}

fn invalid(e: impl std::fmt::Display) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, e.to_string())
}

/// Writes a record.
pub struct RecordWriter {
    out: BufWriter<File>,
    buf: Vec<u8>,
}

impl RecordWriter {
    /// Create `path` and write the magic and the header.
    pub fn create(path: &Path, header: &Header) -> io::Result<Self> {
        let mut out = BufWriter::new(File::create(path)?);
        out.write_all(MAGIC)?;
        let mut w = Self { out, buf: Vec::with_capacity(256) };
        w.write(header)?;
        Ok(w)
    }

    fn write<T: Serialize>(&mut self, value: &T) -> io::Result<()> {
        self.buf.clear();
        bincode::serde::encode_into_std_write(value, &mut self.buf, config()).map_err(invalid)?;
        self.out.write_all(&(self.buf.len() as u32).to_le_bytes())?;
        self.out.write_all(&self.buf)
    }

    /// Append one frame.
    pub fn frame(&mut self, frame: &Frame) -> io::Result<()> {
        self.write(frame)
    }

    /// Flush buffered frames to the file.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

/// A record read back.
#[derive(Debug, Clone)]
pub struct Record {
    /// The header.
    pub header: Header,
    /// Every frame, in the order written.
    pub frames: Vec<Frame>,
    /// The file ended inside a frame.
    pub torn: bool,
}

fn read_frame(r: &mut impl Read) -> io::Result<Option<Vec<u8>>> {
    let mut len = [0u8; 4];
    match r.read_exact(&mut len) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let mut payload = vec![0u8; u32::from_le_bytes(len) as usize];
    r.read_exact(&mut payload)?;
    Ok(Some(payload))
}

/// Read a whole record.
pub fn read(path: &Path) -> io::Result<Record> {
    let mut r = BufReader::new(File::open(path)?);
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic)?;
    if &magic != MAGIC {
        return Err(invalid(format!("{} is not a sea record (bad magic)", path.display())));
    }
    let first = read_frame(&mut r)?.ok_or_else(|| invalid("record has no header"))?;
    let (header, _): (Header, usize) = bincode::serde::decode_from_slice(&first, config()).map_err(invalid)?;
    let mut frames = Vec::new();
    let mut torn = false;
    loop {
        match read_frame(&mut r) {
            Ok(Some(bytes)) => match bincode::serde::decode_from_slice::<Frame, _>(&bytes, config()) {
                Ok((f, _)) => frames.push(f),
                Err(_) => {
                    torn = true;
                    break;
                }
            },
            Ok(None) => break,
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => {
                torn = true;
                break;
            }
            Err(e) => return Err(e),
        }
    }
    Ok(Record { header, frames, torn })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::msg::{CommandMsg, StateMsg};

    #[test]
    fn frames_round_trip_and_a_torn_tail_is_detected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.rec");
        let header =
            Header { contract_version: 1, prefix: "p".into(), clock: "lockstep".into(), config_toml: "x = 1".into() };
        let mut w = RecordWriter::create(&path, &header).unwrap();
        let s = StateMsg { seq: 7, x: [1.0, 2.0, 3.0, 4.0], ..Default::default() };
        w.frame(&Frame::State(s)).unwrap();
        w.frame(&Frame::Command(CommandMsg { seq: 7, u_nm: 0.5, ..Default::default() })).unwrap();
        w.flush().unwrap();
        drop(w);
        let r = read(&path).unwrap();
        assert_eq!(r.header, header);
        assert_eq!(r.frames.len(), 2);
        assert_eq!(r.frames[0], Frame::State(s));
        assert!(!r.torn);
        // Cut the file in the middle of the last frame.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let r = read(&path).unwrap();
        assert_eq!(r.frames.len(), 1);
        assert!(r.torn);
    }
}
