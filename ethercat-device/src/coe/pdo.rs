//! PDO mapping (0x16xx / 0x1Axx) and assignment (0x1C12 / 0x1C13) objects:
//! what may be mapped which way, and the standard download protocol that
//! changes a mapping (subindex 0 to 0, the entries, subindex 0 to the count).

use super::SdoAbort;
use ethercat_wire::objects::{image_bytes, index, Entry};

/// Mapping entries a PDO mapping object holds.
pub const MAX_PDO_ENTRIES: usize = 16;
/// Process data one direction may carry (the SM2/SM3 buffer space), bytes.
pub const MAX_PDO_BYTES: usize = 64;

/// Direction a PDO carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Master to device (RxPDO, SM2, 0x1C12).
    Rx,
    /// Device to master (TxPDO, SM3, 0x1C13).
    Tx,
}

/// A PDO mapping object with its sync-manager assignment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pdo {
    /// Mapping object index (0x16xx / 0x1Axx).
    pub index: u16,
    pub(super) direction: Direction,
    /// Mapped entries (subindex 0).
    pub(super) count: u8,
    /// The mapping values of subindices 1..=16.
    pub(super) raw: [u32; MAX_PDO_ENTRIES],
    /// Assigned to its sync manager (0x1C12:0 / 0x1C13:0, 0 or 1).
    pub(super) assigned: u8,
    /// The active entries (empty unless assigned), rebuilt on every change.
    active: Vec<Entry>,
}

impl Pdo {
    /// A PDO `index` mapping `entries` (at most [`MAX_PDO_ENTRIES`]), assigned to its sync manager.
    pub fn new(index: u16, direction: Direction, entries: &[Entry]) -> Self {
        let mut raw = [0; MAX_PDO_ENTRIES];
        let n = entries.len().min(MAX_PDO_ENTRIES);
        for (r, e) in raw.iter_mut().zip(&entries[..n]) {
            *r = e.mapping();
        }
        let mut pdo =
            Self { index, direction, count: n as u8, raw, assigned: 1, active: Vec::with_capacity(MAX_PDO_ENTRIES) };
        pdo.rebuild();
        pdo
    }

    /// Rebuild the active entries after a change.
    pub(super) fn rebuild(&mut self) {
        self.active.clear();
        if self.assigned == 1 {
            let n = usize::from(self.count);
            self.active.extend(self.raw[..n].iter().map(|v| Entry::from_mapping(*v)));
        }
    }

    /// The entries that travel, in order (empty when unassigned).
    pub fn entries(&self) -> &[Entry] {
        &self.active
    }

    /// Bytes that travel.
    pub fn bytes(&self) -> usize {
        image_bytes(&self.active)
    }

    /// The assignment object (0x1C12 / 0x1C13).
    pub(super) fn assign_index(&self) -> u16 {
        match self.direction {
            Direction::Rx => index::SM2_ASSIGN,
            Direction::Tx => index::SM3_ASSIGN,
        }
    }
}

/// The mappable CiA 402 objects other than the link encoder: direction and width, bits.
fn static_mapping(idx: u16, sub: u8) -> Option<(Direction, u8)> {
    use Direction::*;
    if sub != 0 {
        return None;
    }
    Some(match idx {
        index::CONTROLWORD | index::TARGET_TORQUE | index::MAX_TORQUE => (Rx, 16),
        index::MODES_OF_OPERATION => (Rx, 8),
        index::STATUSWORD | index::TORQUE_ACTUAL | index::ERROR_CODE => (Tx, 16),
        index::MODES_DISPLAY => (Tx, 8),
        index::POSITION_ACTUAL | index::VELOCITY_ACTUAL => (Tx, 32),
        _ => return None,
    })
}

/// Whether `e` may be mapped in `direction` (exists, right width, mappable
/// that way), with the link encoder at `link`.
pub fn mappable(link: (u16, u8), e: Entry, direction: Direction) -> bool {
    let found = if (e.index, e.sub) == link {
        Some((Direction::Tx, 32))
    } else if e.index == link.0 {
        None
    } else {
        static_mapping(e.index, e.sub)
    };
    found == Some((direction, e.bits))
}

/// A download to a PDO mapping or assignment object (the standard
/// protocol: subindex 0 to 0, the subindices, subindex 0 to the count).
pub(super) fn write_pdo(pdo: &mut Pdo, idx: u16, sub: u8, x: i64, link: (u16, u8)) -> Result<(), SdoAbort> {
    if idx == pdo.assign_index() {
        match sub {
            0 if x > 1 => return Err(SdoAbort::ValueTooHigh),
            0 => pdo.assigned = x as u8,
            _ if pdo.assigned != 0 => return Err(SdoAbort::Subindex0NotZero),
            _ if x != i64::from(pdo.index) => return Err(SdoAbort::ValueRangeExceeded),
            _ => {}
        }
    } else if sub == 0 {
        let n = x as usize;
        if n > MAX_PDO_ENTRIES {
            return Err(SdoAbort::ValueTooHigh);
        }
        let entries = pdo.raw[..n].iter().map(|v| Entry::from_mapping(*v));
        if entries.clone().any(|e| !mappable(link, e, pdo.direction)) {
            return Err(SdoAbort::NotMappable);
        }
        if entries.map(|e| e.bytes()).sum::<usize>() > MAX_PDO_BYTES {
            return Err(SdoAbort::PdoLengthExceeded);
        }
        pdo.count = n as u8;
    } else if pdo.count != 0 {
        return Err(SdoAbort::Subindex0NotZero);
    } else if !mappable(link, Entry::from_mapping(x as u32), pdo.direction) {
        return Err(SdoAbort::NotMappable);
    } else {
        pdo.raw[usize::from(sub) - 1] = x as u32;
    }
    pdo.rebuild();
    Ok(())
}
