//! The record file: every message of a run, framed, with a header holding
//! the full config. The only module that knows the encoding (bincode 2).
//!
//! # Format v2
//!
//! The 8-byte magic `SEAREC02`, then frames of
//!
//! | bytes | field |
//! |---|---|
//! | 4 | sync marker `A5 5E C0 DE` |
//! | 1 | kind: 1 header, 2 message, 3 end |
//! | 4 | payload length, little-endian (at most [`MAX_PAYLOAD`]) |
//! | 4 | CRC-32 (IEEE) of kind, length and payload, little-endian |
//! | n | payload (bincode) |
//!
//! The [`Header`] is written twice, one copy after the other, then one
//! frame per [`Frame`], and on an orderly stop an end frame holding the
//! number of message frames. Guarantees:
//!
//! - a frame is used only if its marker, length and checksum are right, so a
//!   damaged byte never yields a wrong value;
//! - after a damaged frame the reader finds the next frame by its marker and
//!   checksum: it loses the frames the damage touched and no others, and
//!   says how many bytes it skipped, and where ([`Damage`]);
//! - a damaged header copy is replaced by the other one;
//! - [`Record::complete`] (end frame present) tells a finished record from
//!   a torn one (a killed recorder: [`Record::torn`]).
//!
//! Records of format v1 (`SEAREC01`: length-prefixed frames without
//! checksums) are still read; damage in them cannot be detected.

use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// File magic and format version.
pub const MAGIC: &[u8; 8] = b"SEAREC02";
/// The magic of format v1.
pub const MAGIC_V1: &[u8; 8] = b"SEAREC01";
/// The marker every frame starts with.
pub const SYNC: [u8; 4] = [0xA5, 0x5E, 0xC0, 0xDE];
/// Longest payload a frame may have, bytes (a longer length is damage).
pub const MAX_PAYLOAD: usize = 1 << 20;
/// Marker, kind, length and checksum, bytes.
const FRAME_OVERHEAD: usize = 13;

const KIND_HEADER: u8 = 1;
const KIND_MESSAGE: u8 = 2;
const KIND_END: u8 = 3;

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

/// Why a record could not be read (each a line a person can act on).
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// The file is empty.
    #[error("{path} is empty: not a sea record (a recorder that never started writes nothing)")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// Neither a known magic nor any valid frame.
    #[error("{path} is not a sea record: no record magic and no valid frame in its {bytes} bytes")]
    NotARecord {
        /// The file.
        path: PathBuf,
        /// Its size, bytes.
        bytes: usize,
    },
    /// A record of a format this build does not know.
    #[error("{path} is a sea record of format {found:?}; this build reads SEAREC01 and SEAREC02")]
    Version {
        /// The file.
        path: PathBuf,
        /// The magic found.
        found: String,
    },
    /// Both header copies damaged (or a v1 header unreadable).
    #[error("{path}: the header (the run's config) is damaged in both copies; the messages cannot be interpreted")]
    NoHeader {
        /// The file.
        path: PathBuf,
    },
}

/// Writes a record.
pub struct RecordWriter {
    out: BufWriter<std::fs::File>,
    buf: Vec<u8>,
    frame: Vec<u8>,
    messages: u64,
}

impl RecordWriter {
    /// Create `path` and write the magic and both header copies.
    pub fn create(path: &Path, header: &Header) -> io::Result<Self> {
        let mut out = BufWriter::new(std::fs::File::create(path)?);
        out.write_all(MAGIC)?;
        let mut w = Self { out, buf: Vec::with_capacity(256), frame: Vec::with_capacity(256), messages: 0 };
        w.write(KIND_HEADER, header)?;
        w.write(KIND_HEADER, header)?;
        Ok(w)
    }

    fn write<T: Serialize>(&mut self, kind: u8, value: &T) -> io::Result<()> {
        self.buf.clear();
        bincode::serde::encode_into_std_write(value, &mut self.buf, config()).map_err(invalid)?;
        encode_frame(kind, &self.buf, &mut self.frame);
        self.out.write_all(&self.frame)
    }

    /// Append one message frame.
    pub fn frame(&mut self, frame: &Frame) -> io::Result<()> {
        self.messages += 1;
        self.write(KIND_MESSAGE, frame)
    }

    /// Flush buffered frames to the file.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// End the record (an orderly stop): the end frame, then flush.
    pub fn finish(&mut self) -> io::Result<()> {
        let n = self.messages;
        self.write(KIND_END, &n)?;
        self.flush()
    }
}

/// `frame` = marker, kind, length, CRC, payload.
fn encode_frame(kind: u8, payload: &[u8], frame: &mut Vec<u8>) {
    frame.clear();
    frame.extend_from_slice(&SYNC);
    frame.push(kind);
    frame.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    frame.extend_from_slice(&[0; 4]);
    frame.extend_from_slice(payload);
    let mut crc = crc32fast::Hasher::new();
    crc.update(&frame[4..9]);
    crc.update(payload);
    frame[9..13].copy_from_slice(&crc.finalize().to_le_bytes());
}

/// A stretch of a record the reader skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Damage {
    /// Offset of the first skipped byte.
    pub offset: usize,
    /// Bytes skipped.
    pub bytes: usize,
    /// Frames that started in it (by their markers; at least 1).
    pub frames: usize,
}

/// A record read back.
#[derive(Debug, Clone)]
pub struct Record {
    /// Format version (1 or 2).
    pub version: u32,
    /// The header.
    pub header: Header,
    /// Every intact message frame, in the order written.
    pub frames: Vec<Frame>,
    /// The file ended inside a frame, with no end frame (a killed recorder).
    pub torn: bool,
    /// The end frame is present (an orderly stop); v1 records have none.
    pub complete: bool,
    /// Stretches skipped as damaged (v2), in file order; a torn tail is not one.
    pub damage: Vec<Damage>,
    /// A header copy was damaged (the other was used).
    pub header_repaired: bool,
}

impl Record {
    /// One line on what the reader found beyond the frames: damage, torn, incomplete.
    pub fn condition(&self) -> String {
        let mut parts = Vec::new();
        if !self.damage.is_empty() {
            let bytes: usize = self.damage.iter().map(|d| d.bytes).sum();
            let frames: usize = self.damage.iter().map(|d| d.frames).sum();
            let at: Vec<String> = self.damage.iter().take(4).map(|d| format!("{}+{}", d.offset, d.bytes)).collect();
            parts.push(format!(
                "damaged: skipped {bytes} bytes in {} places (about {frames} frames lost; at byte {}{})",
                self.damage.len(),
                at.join(", "),
                if self.damage.len() > 4 { ", ..." } else { "" }
            ));
        }
        if self.header_repaired {
            parts.push("one header copy was damaged, the other was used".into());
        }
        let contract = sea_core::msg::CONTRACT_VERSION;
        if self.header.contract_version != contract && self.header.contract_version > 1 {
            parts.push(format!(
                "written by message contract v{} (this build reads v{contract}: frames of a message whose layout changed show as damaged)",
                self.header.contract_version
            ));
        }
        if self.torn {
            parts.push("the record ends in a torn frame (the recorder was stopped mid-write)".into());
        } else if self.version >= 2 && !self.complete {
            parts.push("the record has no end frame (the run did not stop in order)".into());
        }
        parts.join("; ")
    }
}

/// Whether a whole, checksum-valid frame starts at `pos`: (kind, payload, next position).
fn frame_at(data: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let head = data.get(pos..pos + FRAME_OVERHEAD)?;
    if head[..4] != SYNC {
        return None;
    }
    let kind = head[4];
    let len = u32::from_le_bytes([head[5], head[6], head[7], head[8]]) as usize;
    if !(KIND_HEADER..=KIND_END).contains(&kind) || len > MAX_PAYLOAD {
        return None;
    }
    let payload = data.get(pos + FRAME_OVERHEAD..pos + FRAME_OVERHEAD + len)?;
    let mut crc = crc32fast::Hasher::new();
    crc.update(&head[4..9]);
    crc.update(payload);
    let want = u32::from_le_bytes([head[9], head[10], head[11], head[12]]);
    (crc.finalize() == want).then_some((kind, payload, pos + FRAME_OVERHEAD + len))
}

/// The next position after `pos` where a valid frame starts.
fn next_frame(data: &[u8], pos: usize) -> Option<usize> {
    (pos + 1..data.len().saturating_sub(FRAME_OVERHEAD - 1))
        .filter(|&q| data[q] == SYNC[0])
        .find(|&q| frame_at(data, q).is_some())
}

/// Frame markers in `data[from..to]` (how many frames a skipped stretch held).
fn markers(data: &[u8], from: usize, to: usize) -> usize {
    let starts = data[from..to].windows(4).filter(|w| *w == SYNC).count();
    starts + usize::from(data.get(from..from + 4) != Some(&SYNC[..]))
}

/// Read a whole record (any damage reported in it, not as an error).
pub fn read(path: &Path) -> Result<Record, RecordError> {
    let data = std::fs::read(path).map_err(|source| RecordError::Io { path: path.into(), source })?;
    parse(&data, path)
}

/// [`read`] on bytes already in memory; `path` names them in errors.
pub fn parse(data: &[u8], path: &Path) -> Result<Record, RecordError> {
    let mut frames = Vec::new();
    let record = parse_with(data, path, &mut |f| frames.push(f))?;
    Ok(Record { frames, ..record })
}

/// Read a record and hand each intact message frame to `sink` in the order
/// written, without keeping them (a long run's record is gigabytes of
/// frames): the [`Record`] returned has no frames, only what the reader
/// found besides them.
pub fn visit(path: &Path, sink: &mut dyn FnMut(Frame)) -> Result<Record, RecordError> {
    let data = std::fs::read(path).map_err(|source| RecordError::Io { path: path.into(), source })?;
    parse_with(&data, path, sink)
}

/// [`visit`] on bytes in memory.
fn parse_with(data: &[u8], path: &Path, sink: &mut dyn FnMut(Frame)) -> Result<Record, RecordError> {
    if data.is_empty() {
        return Err(RecordError::Empty { path: path.into() });
    }
    match data.get(..8) {
        Some(m) if m == MAGIC_V1 => return parse_v1(data, path, sink),
        // Another version, unless a v2 frame follows (a damaged magic).
        Some(m) if m.starts_with(b"SEAREC") && m != MAGIC && frame_at(data, 8).is_none() => {
            return Err(RecordError::Version { path: path.into(), found: String::from_utf8_lossy(m).into_owned() })
        }
        _ => {}
    }
    let mut damage = Vec::new();
    let mut pos = 8.min(data.len());
    if data.get(..8) != Some(&MAGIC[..]) {
        // A damaged magic: the record starts at its first valid frame, if any.
        let first = if frame_at(data, 0).is_some() { Some(0) } else { next_frame(data, 0) };
        match first {
            Some(q) => {
                damage.push(Damage { offset: 0, bytes: q, frames: markers(data, 0, q).saturating_sub(1) });
                pos = q;
            }
            None => return Err(RecordError::NotARecord { path: path.into(), bytes: data.len() }),
        }
    }
    let (mut header, mut header_copies, mut torn, mut complete) = (None, 0, false, false);
    let mut header_skipped = false;
    while pos < data.len() {
        let Some((kind, payload, next)) = frame_at(data, pos) else {
            match next_frame(data, pos) {
                Some(q) => {
                    header_skipped |= header.is_none();
                    damage.push(Damage { offset: pos, bytes: q - pos, frames: markers(data, pos, q) });
                    pos = q;
                    continue;
                }
                None => {
                    torn = true;
                    break;
                }
            }
        };
        match kind {
            KIND_HEADER => {
                header_copies += 1;
                if header.is_none() {
                    header = bincode::serde::decode_from_slice::<Header, _>(payload, config()).ok().map(|(h, _)| h);
                }
            }
            KIND_MESSAGE => match bincode::serde::decode_from_slice::<Frame, _>(payload, config()) {
                Ok((f, _)) => sink(f),
                // Checksum right, contents not a message of this build: skipped, and said.
                Err(_) => damage.push(Damage { offset: pos, bytes: next - pos, frames: 1 }),
            },
            _ => complete = true,
        }
        pos = next;
    }
    let header = header.ok_or_else(|| RecordError::NoHeader { path: path.into() })?;
    Ok(Record {
        version: 2,
        header,
        frames: Vec::new(),
        torn,
        complete,
        damage,
        header_repaired: header_skipped || header_copies < 2,
    })
}

/// Format v1: `[u32 length][payload]` frames, the first the header.
fn parse_v1(data: &[u8], path: &Path, sink: &mut dyn FnMut(Frame)) -> Result<Record, RecordError> {
    /// The payload at `pos` and the position after it.
    fn at(data: &[u8], pos: usize) -> Option<(&[u8], usize)> {
        let len = u32::from_le_bytes(data.get(pos..pos + 4)?.try_into().ok()?) as usize;
        Some((data.get(pos + 4..pos + 4 + len)?, pos + 4 + len))
    }
    let (h, mut pos) = at(data, 8).ok_or_else(|| RecordError::NoHeader { path: path.into() })?;
    let (header, _) = bincode::serde::decode_from_slice::<Header, _>(h, config())
        .map_err(|_| RecordError::NoHeader { path: path.into() })?;
    let torn = loop {
        let Some((bytes, next)) = at(data, pos) else { break pos < data.len() };
        match bincode::serde::decode_from_slice::<Frame, _>(bytes, config()) {
            Ok((f, _)) => sink(f),
            Err(_) => break true,
        }
        pos = next;
    };
    let frames = Vec::new();
    Ok(Record { version: 1, header, frames, torn, complete: false, damage: Vec::new(), header_repaired: false })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use sea_core::msg::{CommandMsg, PredictionMsg, SafetyMsg, StateMsg};

    fn header() -> Header {
        Header {
            contract_version: 1,
            prefix: "p".into(),
            clock: "lockstep".into(),
            config_toml: sea_core::Config::default().to_toml(),
        }
    }

    /// A record of `cycles` cycles (state, prediction, command, heartbeat each), its frames and
    /// each message frame's byte span.
    fn sample(cycles: u64, finish: bool) -> (Vec<u8>, Vec<Frame>, Vec<std::ops::Range<usize>>, std::ops::Range<usize>) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.rec");
        let mut w = RecordWriter::create(&path, &header()).unwrap();
        let mut frames = Vec::new();
        for k in 0..cycles {
            let t = k as f64 * 5e-4;
            frames.push(Frame::State(StateMsg {
                seq: k,
                x: [t.sin(), t.cos(), 0.1 * t, 1.0 / (1.0 + t)],
                ..Default::default()
            }));
            frames.push(Frame::Prediction(PredictionMsg { seq: k, dis: [t, -t, 2.0 * t, 0.5], ..Default::default() }));
            frames.push(Frame::Command(CommandMsg { seq: k, u_nm: 1e-3 * t.sin(), ..Default::default() }));
            frames.push(Frame::Safety(SafetyMsg { seq: k, enable: 1, ..Default::default() }));
        }
        for f in &frames {
            w.frame(f).unwrap();
        }
        if finish {
            w.finish().unwrap();
        } else {
            w.flush().unwrap();
        }
        drop(w);
        let data = std::fs::read(&path).unwrap();
        // Spans: walk the frames.
        let mut spans = Vec::new();
        let mut pos = 8;
        let mut headers = 8..8;
        while let Some((kind, _, next)) = frame_at(&data, pos) {
            match kind {
                KIND_MESSAGE => spans.push(pos..next),
                KIND_HEADER => headers = headers.start..next,
                _ => {}
            }
            pos = next;
        }
        (data, frames, spans, headers)
    }

    #[test]
    fn frames_round_trip_and_an_orderly_end_tells_complete_from_torn() {
        let (data, frames, _, _) = sample(3, true);
        let r = parse(&data, Path::new("r.rec")).unwrap();
        assert_eq!((r.version, r.frames.as_slice(), r.torn, r.complete), (2, frames.as_slice(), false, true));
        assert_eq!(r.header, header());
        assert!(r.damage.is_empty() && !r.header_repaired && r.condition().is_empty());
        // Cut in the last frame: torn, the frames before kept.
        let (data, frames, spans, _) = sample(3, false);
        let cut = &data[..spans.last().unwrap().end - 3];
        let r = parse(cut, Path::new("r.rec")).unwrap();
        assert_eq!(r.frames, frames[..frames.len() - 1]);
        assert!(r.torn && !r.complete && r.condition().contains("torn"));
        // Whole frames but no end frame: not torn, not complete.
        let r = parse(&data, Path::new("r.rec")).unwrap();
        assert!(!r.torn && !r.complete && r.condition().contains("no end frame"));
    }

    #[test]
    fn bad_files_are_refused_with_one_line_each() {
        let p = Path::new("x.rec");
        let line = |e: RecordError| {
            let s = e.to_string();
            assert_eq!(s.lines().count(), 1, "{s}");
            s
        };
        assert!(line(parse(&[], p).unwrap_err()).contains("is empty"));
        assert!(line(parse(b"hello world, not a record", p).unwrap_err()).contains("not a sea record"));
        assert!(line(parse(b"SEAREC07rest", p).unwrap_err()).contains("format \"SEAREC07\""));
        let (mut data, _, _, headers) = sample(2, true);
        for b in &mut data[headers] {
            *b ^= 0x40;
        }
        assert!(line(parse(&data, p).unwrap_err()).contains("damaged in both copies"));
    }

    #[test]
    fn a_damaged_header_copy_is_replaced_by_the_other() {
        let (mut data, frames, _, headers) = sample(2, true);
        data[headers.start + 20] ^= 0xFF;
        let r = parse(&data, Path::new("r.rec")).unwrap();
        assert_eq!((&r.header, &r.frames), (&header(), &frames));
        assert!(r.header_repaired && r.condition().contains("header copy"));
    }

    #[test]
    fn v1_records_still_read() {
        let mut data = MAGIC_V1.to_vec();
        let mut push = |bytes: Vec<u8>| {
            data.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
            data.extend_from_slice(&bytes);
        };
        push(bincode::serde::encode_to_vec(header(), config()).unwrap());
        let f = Frame::Command(CommandMsg { seq: 3, u_nm: 0.25, ..Default::default() });
        push(bincode::serde::encode_to_vec(f, config()).unwrap());
        let r = parse(&data, Path::new("old.rec")).unwrap();
        assert_eq!((r.version, r.frames, r.torn, r.complete), (1, vec![f], false, false));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        /// Flips anywhere and a truncation: no panic; every frame read is
        /// one written, in order, bit for bit; the only frames lost are
        /// those the damage touched (and the one a cut tore).
        #[test]
        fn damage_loses_only_the_frames_it_touches(
            flips in proptest::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 0..12),
            cut in proptest::option::of(any::<prop::sample::Index>()),
        ) {
            let (mut data, frames, spans, headers) = sample(40, true);
            let mut touched: Vec<bool> = vec![false; spans.len()];
            for (at, mask) in &flips {
                let i = at.index(data.len());
                data[i] ^= mask;
                if let Some(f) = spans.iter().position(|s| s.contains(&i)) {
                    touched[f] = true;
                }
            }
            let len = cut.map_or(data.len(), |c| c.index(data.len() + 1));
            for (f, s) in spans.iter().enumerate() {
                if s.end > len {
                    touched[f] = true;
                }
            }
            let both_headers = flips.iter().filter(|(at, _)| headers.contains(&at.index(data.len()))).count() >= 2
                || len < headers.end;
            match parse(&data[..len], Path::new("r.rec")) {
                Ok(r) => {
                    // A subsequence of the written frames, bit for bit.
                    let mut it = frames.iter().enumerate();
                    let mut kept = vec![false; frames.len()];
                    for f in &r.frames {
                        let (i, _) = it.by_ref().find(|(_, g)| *g == f).expect("a frame read was never written");
                        kept[i] = true;
                    }
                    for (i, k) in kept.iter().enumerate() {
                        prop_assert!(*k || touched[i], "frame {i} lost without being touched");
                    }
                }
                Err(RecordError::NoHeader { .. }) => prop_assert!(both_headers || len < headers.end + 1),
                Err(RecordError::Empty { .. }) => prop_assert_eq!(len, 0),
                Err(RecordError::NotARecord { .. }) => prop_assert!(len < headers.end),
                // The magic damaged into another version's, and the first frame
                // after it damaged or cut too: nothing tells it from a record of
                // that version.
                Err(RecordError::Version { .. }) => {
                    let magic_hit = flips.iter().any(|(at, _)| at.index(data.len()) < 8);
                    let header_hit = flips.iter().any(|(at, _)| headers.contains(&at.index(data.len())));
                    prop_assert!(magic_hit && (header_hit || len < headers.end), "a version error without cause")
                }
                Err(e) => prop_assert!(false, "unexpected error {e}"),
            }
        }
    }
}
