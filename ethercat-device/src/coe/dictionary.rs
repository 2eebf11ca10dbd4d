//! The object dictionary of a CiA 402 drive in cyclic synchronous torque
//! mode: identity (0x1000, 0x1008, 0x1018), sync-manager communication
//! types (0x1C00), the PDO objects (`pdo`) and the drive objects,
//! each with its data type and who may write it (and in which AL state).

use super::pdo::{write_pdo, Pdo, MAX_PDO_ENTRIES};
use super::SdoAbort;
use crate::esc_device::AlState;
use ethercat_wire::objects::index;

/// CiA 402 device type (0x1000): servo drive profile 402.
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// Sync manager communication types (0x1C00:1-4, ETG.1000.6), in the
/// order of the SII SyncManager category: SM0 mailbox receive (1), SM1
/// mailbox send (2), SM2 process data outputs (3), SM3 process data inputs (4).
pub const SM_COMM_TYPES: [u8; 4] = [1, 2, 3, 4];

/// The values of the drive objects that change at run time (what the
/// process data and the SDOs read and write).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveObjects {
    /// Controlword 0x6040.
    pub controlword: u16,
    /// Statusword 0x6041.
    pub statusword: u16,
    /// Modes of operation 0x6060 (0x6061 displays it).
    pub mode: i8,
    /// Target torque 0x6071, per mille of the rated torque.
    pub target_torque: i16,
    /// Max torque 0x6072, per mille of the rated torque.
    pub max_torque: u16,
    /// Position actual 0x6064, counts.
    pub position: i32,
    /// Velocity actual 0x606C, velocity units.
    pub velocity: i32,
    /// Torque actual 0x6077, per mille of the rated torque.
    pub torque_actual: i16,
    /// The link encoder (configured object), counts.
    pub link_position: i32,
    /// Error code 0x603F.
    pub error_code: u16,
    /// Quick-stop option code 0x605A.
    pub quick_stop_option: i16,
    /// Fault reaction option code 0x605E.
    pub fault_reaction_option: i16,
}

/// The identity objects (0x1000, 0x1008, 0x1018) and the constants of the dictionary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// Vendor ID (0x1018:1).
    pub vendor_id: u32,
    /// Product code (0x1018:2).
    pub product_code: u32,
    /// Revision (0x1018:3).
    pub revision: u32,
    /// Serial number (0x1018:4).
    pub serial: u32,
    /// Device name (0x1008).
    pub name: String,
    /// Motor rated torque (0x6076), mN m.
    pub rated_torque_mnm: u32,
    /// The link encoder object `index:sub` (i32).
    pub link: (u16, u8),
}

/// Data types of the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Ty {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    Str,
}

impl Ty {
    pub(super) fn bytes(self) -> usize {
        match self {
            Ty::U8 | Ty::I8 => 1,
            Ty::U16 | Ty::I16 => 2,
            Ty::U32 | Ty::I32 => 4,
            Ty::Str => 0,
        }
    }

    pub(super) fn signed(self) -> bool {
        matches!(self, Ty::I8 | Ty::I16 | Ty::I32)
    }
}

/// Who may write an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Access {
    ReadOnly,
    ReadWrite,
    /// Writable in Pre-Op only.
    PreOp,
}

/// What the dictionary knows about one `index:sub`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Object {
    pub(super) ty: Ty,
    pub(super) access: Access,
}

const fn obj(ty: Ty, access: Access) -> Object {
    Object { ty, access }
}

/// A read value.
pub(super) enum Value<'a> {
    Int(i64),
    Str(&'a [u8]),
}

/// The object dictionary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Dictionary {
    /// Identity and constants.
    pub identity: Identity,
    /// Run-time values.
    pub values: DriveObjects,
    /// RxPDO (outputs).
    pub rx: Pdo,
    /// TxPDO (inputs).
    pub tx: Pdo,
}

impl Dictionary {
    /// A dictionary with `identity`, initial `values` and the two PDOs.
    pub fn new(identity: Identity, values: DriveObjects, rx: Pdo, tx: Pdo) -> Self {
        Self { identity, values, rx, tx }
    }

    /// The description of `index:sub`, or the abort code.
    pub(super) fn describe(&self, idx: u16, sub: u8) -> Result<Object, SdoAbort> {
        use Access::*;
        let only0 = |o: Object| if sub == 0 { Ok(o) } else { Err(SdoAbort::SubindexNotFound) };
        let (li, ls) = self.identity.link;
        if idx == li {
            return match sub {
                _ if sub == ls => Ok(obj(Ty::I32, ReadOnly)),
                0 => Ok(obj(Ty::U8, ReadOnly)),
                _ => Err(SdoAbort::SubindexNotFound),
            };
        }
        for pdo in [&self.rx, &self.tx] {
            if idx == pdo.index {
                return match usize::from(sub) {
                    0 => Ok(obj(Ty::U8, PreOp)),
                    s if s <= MAX_PDO_ENTRIES => Ok(obj(Ty::U32, PreOp)),
                    _ => Err(SdoAbort::SubindexNotFound),
                };
            }
            if idx == pdo.assign_index() {
                return match sub {
                    0 => Ok(obj(Ty::U8, PreOp)),
                    1 => Ok(obj(Ty::U16, PreOp)),
                    _ => Err(SdoAbort::SubindexNotFound),
                };
            }
        }
        match idx {
            index::DEVICE_TYPE => only0(obj(Ty::U32, ReadOnly)),
            index::DEVICE_NAME => only0(obj(Ty::Str, ReadOnly)),
            index::IDENTITY => match sub {
                0 => Ok(obj(Ty::U8, ReadOnly)),
                1..=4 => Ok(obj(Ty::U32, ReadOnly)),
                _ => Err(SdoAbort::SubindexNotFound),
            },
            index::SM_COMM_TYPE if usize::from(sub) <= SM_COMM_TYPES.len() => Ok(obj(Ty::U8, ReadOnly)),
            index::SM_COMM_TYPE => Err(SdoAbort::SubindexNotFound),
            index::ERROR_CODE => only0(obj(Ty::U16, ReadOnly)),
            index::CONTROLWORD => only0(obj(Ty::U16, ReadWrite)),
            index::STATUSWORD => only0(obj(Ty::U16, ReadOnly)),
            index::QUICK_STOP_OPTION | index::FAULT_REACTION_OPTION => only0(obj(Ty::I16, ReadWrite)),
            index::MODES_OF_OPERATION => only0(obj(Ty::I8, ReadWrite)),
            index::MODES_DISPLAY => only0(obj(Ty::I8, ReadOnly)),
            index::POSITION_ACTUAL | index::VELOCITY_ACTUAL => only0(obj(Ty::I32, ReadOnly)),
            index::TARGET_TORQUE => only0(obj(Ty::I16, ReadWrite)),
            index::MAX_TORQUE => only0(obj(Ty::U16, ReadWrite)),
            index::RATED_TORQUE => only0(obj(Ty::U32, ReadOnly)),
            index::TORQUE_ACTUAL => only0(obj(Ty::I16, ReadOnly)),
            _ => Err(SdoAbort::ObjectNotFound),
        }
    }

    pub(super) fn read(&self, idx: u16, sub: u8) -> Result<(Ty, Value<'_>), SdoAbort> {
        let o = self.describe(idx, sub)?;
        let v = &self.values;
        let id = &self.identity;
        let int = |x: i64| Ok((o.ty, Value::Int(x)));
        for pdo in [&self.rx, &self.tx] {
            if idx == pdo.index {
                return match sub {
                    0 => int(pdo.count.into()),
                    s => int(pdo.raw[usize::from(s) - 1].into()),
                };
            }
            if idx == pdo.assign_index() {
                return int(if sub == 0 { pdo.assigned.into() } else { pdo.index.into() });
            }
        }
        if idx == id.link.0 {
            return int(if sub == id.link.1 { v.link_position.into() } else { id.link.1.into() });
        }
        match idx {
            index::DEVICE_TYPE => int(DEVICE_TYPE.into()),
            index::DEVICE_NAME => Ok((Ty::Str, Value::Str(id.name.as_bytes()))),
            index::IDENTITY => int(match sub {
                0 => 4,
                1 => id.vendor_id.into(),
                2 => id.product_code.into(),
                3 => id.revision.into(),
                _ => id.serial.into(),
            }),
            index::SM_COMM_TYPE => int(match sub {
                0 => SM_COMM_TYPES.len() as i64,
                s => SM_COMM_TYPES[usize::from(s) - 1].into(),
            }),
            index::ERROR_CODE => int(v.error_code.into()),
            index::CONTROLWORD => int(v.controlword.into()),
            index::STATUSWORD => int(v.statusword.into()),
            index::QUICK_STOP_OPTION => int(v.quick_stop_option.into()),
            index::FAULT_REACTION_OPTION => int(v.fault_reaction_option.into()),
            index::MODES_OF_OPERATION | index::MODES_DISPLAY => int(v.mode.into()),
            index::POSITION_ACTUAL => int(v.position.into()),
            index::VELOCITY_ACTUAL => int(v.velocity.into()),
            index::TARGET_TORQUE => int(v.target_torque.into()),
            index::MAX_TORQUE => int(v.max_torque.into()),
            index::RATED_TORQUE => int(id.rated_torque_mnm.into()),
            _ => int(v.torque_actual.into()),
        }
    }

    /// SDO download of `data` to `idx:sub` in AL state `al_state` (None: the status codes no state).
    pub(super) fn write(&mut self, idx: u16, sub: u8, data: &[u8], al_state: Option<AlState>) -> Result<(), SdoAbort> {
        let o = self.describe(idx, sub)?;
        match o.access {
            Access::ReadOnly => return Err(SdoAbort::ReadOnly),
            Access::PreOp if al_state != Some(AlState::PreOp) => return Err(SdoAbort::DeviceState),
            _ => {}
        }
        let n = o.ty.bytes();
        if data.len() != n {
            return Err(SdoAbort::LengthMismatch);
        }
        let mut raw = [0u8; 8];
        raw[..n].copy_from_slice(data);
        let mut x = i64::from_le_bytes(raw);
        if o.ty.signed() {
            let shift = 64 - 8 * n as u32;
            x = (x << shift) >> shift;
        }
        let link = self.identity.link;
        for pdo in [&mut self.rx, &mut self.tx] {
            if idx == pdo.index || idx == pdo.assign_index() {
                return write_pdo(pdo, idx, sub, x, link);
            }
        }
        self.write_value(idx, x)
    }

    fn write_value(&mut self, idx: u16, x: i64) -> Result<(), SdoAbort> {
        let v = &mut self.values;
        match idx {
            index::CONTROLWORD => v.controlword = x as u16,
            index::TARGET_TORQUE => v.target_torque = x as i16,
            index::MAX_TORQUE if x <= i64::from(i16::MAX) => v.max_torque = x as u16,
            index::MODES_OF_OPERATION if x == i64::from(ethercat_wire::cia402::MODE_CST) => v.mode = x as i8,
            index::QUICK_STOP_OPTION => v.quick_stop_option = x as i16,
            index::FAULT_REACTION_OPTION => v.fault_reaction_option = x as i16,
            _ => return Err(SdoAbort::ValueRangeExceeded),
        }
        Ok(())
    }
}
