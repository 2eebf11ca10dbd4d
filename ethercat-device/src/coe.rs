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

use crate::esc_device::{sync_manager, AlState};
use ethercat_wire::objects::{image_bytes, index, Entry};

/// SDO abort codes (CiA 301; 0x0601_0003 from ETG.1000.6) the server answers with.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoAbort {
    /// Client/server command specifier not valid or unknown (0x0504_0001).
    InvalidCommand = 0x0504_0001,
    /// Out of memory (0x0504_0005): the response does not fit the read mailbox.
    OutOfMemory = 0x0504_0005,
    /// Unsupported access to an object (0x0601_0000), e.g. complete access.
    UnsupportedAccess = 0x0601_0000,
    /// Attempt to write a read-only object (0x0601_0002).
    ReadOnly = 0x0601_0002,
    /// Subindex cannot be written, subindex 0 must be 0 for write access (0x0601_0003).
    Subindex0NotZero = 0x0601_0003,
    /// Object does not exist in the object dictionary (0x0602_0000).
    ObjectNotFound = 0x0602_0000,
    /// Object cannot be mapped to the PDO (0x0604_0041).
    NotMappable = 0x0604_0041,
    /// The number and length of the objects to be mapped would exceed the PDO length (0x0604_0042).
    PdoLengthExceeded = 0x0604_0042,
    /// Data type does not match, length of service parameter does not match (0x0607_0010).
    LengthMismatch = 0x0607_0010,
    /// Subindex does not exist (0x0609_0011).
    SubindexNotFound = 0x0609_0011,
    /// Value range of parameter exceeded (0x0609_0030).
    ValueRangeExceeded = 0x0609_0030,
    /// Value of parameter written too high (0x0609_0031).
    ValueTooHigh = 0x0609_0031,
    /// Data cannot be transferred or stored because of the present device state (0x0800_0022).
    DeviceState = 0x0800_0022,
}

impl SdoAbort {
    /// The abort code as it goes on the wire (little endian).
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// What the code means (the CiA 301 wording, shortened).
    const fn meaning(self) -> &'static str {
        match self {
            SdoAbort::InvalidCommand => "client/server command specifier not valid or unknown",
            SdoAbort::OutOfMemory => "out of memory",
            SdoAbort::UnsupportedAccess => "unsupported access to an object",
            SdoAbort::ReadOnly => "attempt to write a read-only object",
            SdoAbort::Subindex0NotZero => "subindex cannot be written, subindex 0 must be 0",
            SdoAbort::ObjectNotFound => "object does not exist in the object dictionary",
            SdoAbort::NotMappable => "object cannot be mapped to the PDO",
            SdoAbort::PdoLengthExceeded => "mapped objects would exceed the PDO length",
            SdoAbort::LengthMismatch => "data type or length of service parameter does not match",
            SdoAbort::SubindexNotFound => "subindex does not exist",
            SdoAbort::ValueRangeExceeded => "value range of parameter exceeded",
            SdoAbort::ValueTooHigh => "value of parameter written too high",
            SdoAbort::DeviceState => "data cannot be transferred or stored in the present device state",
        }
    }
}

impl std::fmt::Display for SdoAbort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SDO abort {:#010x}: {}", self.code(), self.meaning())
    }
}

impl std::error::Error for SdoAbort {}

/// Mailbox header length, bytes.
pub const MAILBOX_HEADER: usize = 6;
/// Mailbox type CoE.
const MAILBOX_COE: u8 = 3;
/// CoE services (bits 12-15 of the CoE header).
const SERVICE_SDO_REQUEST: u16 = 2;
const SERVICE_SDO_RESPONSE: u16 = 3;
const SERVICE_SDO_INFO: u16 = 8;
/// Mapping entries a PDO mapping object holds.
pub const MAX_PDO_ENTRIES: usize = 16;
/// Process data one direction may carry (the SM2/SM3 buffer space), bytes.
pub const MAX_PDO_BYTES: usize = 64;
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
    direction: Direction,
    count: u8,
    raw: [u32; MAX_PDO_ENTRIES],
    assigned: u8,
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

    fn rebuild(&mut self) {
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
    fn assign_index(&self) -> u16 {
        match self.direction {
            Direction::Rx => index::SM2_ASSIGN,
            Direction::Tx => index::SM3_ASSIGN,
        }
    }
}

/// Data types of the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ty {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    Str,
}

impl Ty {
    fn bytes(self) -> usize {
        match self {
            Ty::U8 | Ty::I8 => 1,
            Ty::U16 | Ty::I16 => 2,
            Ty::U32 | Ty::I32 => 4,
            Ty::Str => 0,
        }
    }

    fn signed(self) -> bool {
        matches!(self, Ty::I8 | Ty::I16 | Ty::I32)
    }
}

/// Who may write an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Access {
    ReadOnly,
    ReadWrite,
    /// Writable in Pre-Op only.
    PreOp,
}

/// What the dictionary knows about one `index:sub`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Object {
    ty: Ty,
    access: Access,
}

const fn obj(ty: Ty, access: Access) -> Object {
    Object { ty, access }
}

/// A read value.
enum Value<'a> {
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
    fn describe(&self, idx: u16, sub: u8) -> Result<Object, SdoAbort> {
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

    fn read(&self, idx: u16, sub: u8) -> Result<(Ty, Value<'_>), SdoAbort> {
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
    fn write(&mut self, idx: u16, sub: u8, data: &[u8], al_state: Option<AlState>) -> Result<(), SdoAbort> {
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
fn write_pdo(pdo: &mut Pdo, idx: u16, sub: u8, x: i64, link: (u16, u8)) -> Result<(), SdoAbort> {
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

/// Writes one mailbox response into the read-mailbox buffer.
struct Reply<'a> {
    buf: &'a mut [u8],
    counter: u8,
}

impl Reply<'_> {
    /// Mailbox header of type `kind` and `len` bytes after it, then the CoE header of `service`.
    fn header(&mut self, kind: u8, len: usize, service: u16) -> Option<usize> {
        let total = MAILBOX_HEADER + len;
        if total > self.buf.len() || len < 2 {
            return None;
        }
        self.buf[..total].fill(0);
        self.buf[0..2].copy_from_slice(&(len as u16).to_le_bytes());
        self.buf[5] = kind | (self.counter & 0x07) << 4;
        self.buf[6..8].copy_from_slice(&(service << 12).to_le_bytes());
        Some(total)
    }

    /// An SDO response: `cmd`, `index:sub` and the payload after the SDO header.
    fn sdo(&mut self, cmd: u8, idx: u16, sub: u8, payload: &[u8]) -> Option<usize> {
        self.sdo_service(SERVICE_SDO_RESPONSE, cmd, idx, sub, payload)
    }

    /// An SDO frame of CoE `service`: `cmd`, `index:sub` and the payload after the SDO header.
    fn sdo_service(&mut self, service: u16, cmd: u8, idx: u16, sub: u8, payload: &[u8]) -> Option<usize> {
        let total = self.header(MAILBOX_COE, 6 + payload.len().max(4), service)?;
        self.buf[8] = cmd;
        self.buf[9..11].copy_from_slice(&idx.to_le_bytes());
        self.buf[11] = sub;
        self.buf[12..12 + payload.len()].copy_from_slice(payload);
        Some(total)
    }

    /// Abort SDO Transfer: CoE service SDO request (2), not response
    /// (ETG.1000.6 5.6.2.7.1, Table 40). SOEM takes an abort with service 3
    /// for an upload response (and the abort code for its length).
    fn abort(&mut self, idx: u16, sub: u8, code: SdoAbort) -> Option<usize> {
        self.sdo_service(SERVICE_SDO_REQUEST, 0x80, idx, sub, &code.code().to_le_bytes())
    }
}

impl Dictionary {
    /// Answer the mailbox request `req` (the write-mailbox buffer) into
    /// `resp` (the read-mailbox buffer) in AL state `al_state` (None: the AL
    /// status codes no state; objects writable in Pre-Op only refuse), with mailbox
    /// counter `counter` (1-7). Returns the response length, bytes (None: no
    /// response, e.g. an abort from the master or a malformed request).
    pub fn serve(&mut self, req: &[u8], resp: &mut [u8], al_state: Option<AlState>, counter: u8) -> Option<usize> {
        let mut reply = Reply { buf: resp, counter };
        let len = usize::from(u16::from_le_bytes([*req.first()?, *req.get(1)?]));
        let body = req.get(MAILBOX_HEADER..MAILBOX_HEADER + len)?;
        if req[5] & 0x0F != MAILBOX_COE {
            // Mailbox error (type 0): service 1, detail 2 = unsupported protocol.
            let total = reply.header(0, 4, 0)?;
            reply.buf[6..10].copy_from_slice(&[0x01, 0x00, 0x02, 0x00]);
            return Some(total);
        }
        let service = u16::from_le_bytes([*body.first()?, *body.get(1)?]) >> 12;
        if service == SERVICE_SDO_INFO {
            // SDO information error request (opcode 7): not supported.
            let total = reply.header(MAILBOX_COE, 10, SERVICE_SDO_INFO)?;
            reply.buf[8] = 0x07;
            reply.buf[12..16].copy_from_slice(&SdoAbort::UnsupportedAccess.code().to_le_bytes());
            return Some(total);
        }
        if service != SERVICE_SDO_REQUEST || body.len() < 6 {
            return None;
        }
        let (cmd, idx, sub) = (body[2], u16::from_le_bytes([body[3], body[4]]), body[5]);
        let data = &body[6..];
        if cmd & 0x10 != 0 {
            return reply.abort(idx, sub, SdoAbort::UnsupportedAccess);
        }
        match cmd >> 5 {
            1 => match self.download(cmd, idx, sub, data, al_state) {
                Ok(()) => reply.sdo(0x60, idx, sub, &[0; 4]),
                Err(code) => reply.abort(idx, sub, code),
            },
            2 => self.upload(&mut reply, idx, sub),
            4 => None,
            _ => reply.abort(idx, sub, SdoAbort::InvalidCommand),
        }
    }

    /// The data of an initiate-download request (expedited or normal), stored.
    fn download(&mut self, cmd: u8, idx: u16, sub: u8, data: &[u8], al_state: Option<AlState>) -> Result<(), SdoAbort> {
        let value = if cmd & 0x02 != 0 {
            let n = if cmd & 0x01 != 0 {
                4 - usize::from((cmd >> 2) & 0x03)
            } else {
                self.describe(idx, sub).map_or(4, |o| o.ty.bytes().clamp(1, 4))
            };
            data.get(..n)
        } else {
            let size = data.get(..4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
            size.and_then(|n| data.get(4..4 + n))
        };
        let value = value.ok_or(SdoAbort::LengthMismatch)?;
        self.write(idx, sub, value, al_state)
    }

    /// An upload: expedited up to 4 bytes, normal (not segmented) beyond.
    fn upload(&self, reply: &mut Reply<'_>, idx: u16, sub: u8) -> Option<usize> {
        match self.read(idx, sub) {
            Err(code) => reply.abort(idx, sub, code),
            Ok((ty, Value::Int(x))) => {
                let n = ty.bytes();
                let cmd = 0x43 | ((4 - n as u8) << 2);
                let mut payload = [0u8; 4];
                payload[..n].copy_from_slice(&x.to_le_bytes()[..n]);
                reply.sdo(cmd, idx, sub, &payload)
            }
            Ok((_, Value::Str(s))) => {
                if 16 + s.len() > reply.buf.len() {
                    return reply.abort(idx, sub, SdoAbort::OutOfMemory);
                }
                let total = reply.sdo(0x41, idx, sub, &(s.len() as u32).to_le_bytes())?;
                let total = total.max(16 + s.len());
                reply.buf[0..2].copy_from_slice(&((total - MAILBOX_HEADER) as u16).to_le_bytes());
                reply.buf[16..16 + s.len()].copy_from_slice(s);
                Some(total)
            }
        }
    }
}

/// The mailbox plumbing over the ESC memory: a request written up to the
/// last byte of the SM0 buffer is served at once (so 0x0805 bit 3 always
/// reads 0), its response goes into the SM1 buffer and 0x080D bit 3 reads 1
/// until the master has read the SM1 buffer up to its last byte.
#[derive(Debug, Clone, Default)]
pub struct Mailbox {
    pending: bool,
    counter: u8,
    request: Vec<u8>,
}

/// Status byte of sync manager `n`.
fn status_register(n: u16) -> u16 {
    crate::esc_device::REG_SM0 + 8 * n + 5
}

impl Mailbox {
    /// A mailbox with room for requests of `capacity` bytes (no allocation per request below it).
    pub fn new(capacity: usize) -> Self {
        Self { pending: false, counter: 0, request: Vec::with_capacity(capacity) }
    }

    /// Whether a response waits in the read mailbox.
    pub fn pending(&self) -> bool {
        self.pending
    }

    /// Forget any waiting response (Init).
    pub fn reset(&mut self) {
        self.pending = false;
    }

    /// Refresh the mailbox status bytes before a read; a read of the SM1
    /// buffer's last byte takes the response.
    pub fn before_read(&mut self, mem: &mut [u8], addr: u16, len: u16) {
        use crate::esc_device::overlaps;
        let sm1 = sync_manager(mem, 1);
        if overlaps(addr, len, status_register(0), 1) {
            mem[status_register(0) as usize] = 0;
        }
        if overlaps(addr, len, status_register(1), 1) {
            mem[status_register(1) as usize] = if self.pending && sm1.enabled { 0x08 } else { 0 };
        }
        if sm1.enabled && sm1.covers_last_byte(addr, len) {
            self.pending = false;
        }
    }

    /// Serve a request once the master wrote the SM0 buffer's last byte.
    pub fn after_write(&mut self, mem: &mut [u8], addr: u16, len: u16, dict: &mut Dictionary) {
        let (sm0, sm1) = (sync_manager(mem, 0), sync_manager(mem, 1));
        let state = crate::esc_device::DeviceRegisters::al_state(mem);
        if !(sm0.enabled && sm1.enabled && sm0.covers_last_byte(addr, len)) || state == Some(AlState::Init) {
            return;
        }
        let area = |sm: crate::esc_device::SyncManager| {
            let start = usize::from(sm.start);
            start..(start + usize::from(sm.len)).min(mem.len())
        };
        let (req, resp) = (area(sm0), area(sm1));
        if req.start < resp.end && resp.start < req.end {
            return; // overlapping mailboxes: a configuration no master uses
        }
        self.request.clear();
        self.request.extend_from_slice(&mem[req]);
        self.counter = self.counter % 7 + 1;
        let buf = &mut mem[resp];
        if dict.serve(&self.request, buf, state, self.counter).is_some() {
            self.pending = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ethercat_wire::objects::ProcessImage;

    fn dict() -> Dictionary {
        let link = Entry::new(index::ADDITIONAL_POSITION, 1, 32);
        let img = ProcessImage::cst(index::RX_PDO, index::TX_PDO, link);
        let identity = Identity {
            vendor_id: 0xACE,
            product_code: 0x5EA0_0402,
            revision: 1,
            serial: 7,
            name: "EMU1".into(),
            rated_torque_mnm: 30,
            link: (link.index, link.sub),
        };
        let values = DriveObjects { max_torque: 1000, ..DriveObjects::default() };
        let rx = Pdo::new(img.rx_pdo, Direction::Rx, &img.rx);
        let tx = Pdo::new(img.tx_pdo, Direction::Tx, &img.tx);
        Dictionary::new(identity, values, rx, tx)
    }

    /// An SDO request as ethercrab sends it (counter 0), answered in `state`.
    fn sdo(d: &mut Dictionary, state: AlState, cmd: u8, idx: u16, sub: u8, data: [u8; 4]) -> Vec<u8> {
        let mut req = vec![0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20, cmd];
        req.extend_from_slice(&idx.to_le_bytes());
        req.push(sub);
        req.extend_from_slice(&data);
        req.resize(128, 0);
        let mut resp = [0xAAu8; 128];
        let n = d.serve(&req, &mut resp, Some(state), 0).expect("a response");
        resp[..n].to_vec()
    }

    fn upload(d: &mut Dictionary, idx: u16, sub: u8) -> Vec<u8> {
        sdo(d, AlState::PreOp, 0x40, idx, sub, [0; 4])
    }

    fn write(d: &mut Dictionary, state: AlState, idx: u16, sub: u8, v: &[u8]) -> Result<(), u32> {
        let mut data = [0u8; 4];
        data[..v.len()].copy_from_slice(v);
        let cmd = 0x23 | ((4 - v.len() as u8) << 2);
        let r = sdo(d, state, cmd, idx, sub, data);
        match r[8] {
            0x60 => Ok(()),
            0x80 => Err(u32::from_le_bytes([r[12], r[13], r[14], r[15]])),
            c => panic!("unexpected response command {c:#04x}"),
        }
    }

    fn abort_code(r: &[u8]) -> Option<u32> {
        (r[8] == 0x80).then(|| u32::from_le_bytes([r[12], r[13], r[14], r[15]]))
    }

    #[test]
    fn uploads_are_byte_exact() {
        let mut d = dict();
        // The example of the notes: 0x1C13:0 = 1, expedited u8.
        assert_eq!(upload(&mut d, 0x1C13, 0), [0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x30, 0x4f, 0x13, 0x1c, 0, 1, 0, 0, 0]);
        // u16 PDO index, u32 mapping value.
        assert_eq!(&upload(&mut d, 0x1C12, 1)[8..16], &[0x4b, 0x12, 0x1c, 0x01, 0x00, 0x16, 0, 0]);
        assert_eq!(&upload(&mut d, 0x1600, 2)[8..16], &[0x43, 0x00, 0x16, 0x02, 0x10, 0x00, 0x71, 0x60]);
        assert_eq!(&upload(&mut d, 0x1A00, 0)[12..13], &[6]);
        assert_eq!(&upload(&mut d, 0x1018, 4)[12..16], &7u32.to_le_bytes());
        // Sync manager communication types: 4 sync managers, mailbox out/in, outputs, inputs.
        assert_eq!(&upload(&mut d, 0x1C00, 0)[8..13], &[0x4f, 0x00, 0x1c, 0x00, 4]);
        let types: Vec<u8> = (1..=4).map(|s| upload(&mut d, 0x1C00, s)[12]).collect();
        assert_eq!(types, [1, 2, 3, 4]);
        // Normal upload of the name: mailbox length 10 + n, complete size, data.
        let r = upload(&mut d, 0x1008, 0);
        assert_eq!(r, [0x0e, 0, 0, 0, 0, 0x03, 0x00, 0x30, 0x41, 0x08, 0x10, 0x00, 4, 0, 0, 0, b'E', b'M', b'U', b'1']);
        // A signed i8 is not sign-extended into the unused bytes.
        d.values.mode = -1;
        assert_eq!(&upload(&mut d, index::MODES_DISPLAY, 0)[8..16], &[0x4f, 0x61, 0x60, 0, 0xff, 0, 0, 0]);
    }

    #[test]
    fn downloads_store_values_and_answer_with_0x60() {
        let mut d = dict();
        let r = sdo(&mut d, AlState::PreOp, 0x2F, index::MODES_OF_OPERATION, 0, [10, 0, 0, 0]);
        assert_eq!(r, [0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x30, 0x60, 0x60, 0x60, 0, 0, 0, 0, 0]);
        assert_eq!(upload(&mut d, index::MODES_DISPLAY, 0)[12], 10);
        assert_eq!(write(&mut d, AlState::Op, index::MAX_TORQUE, 0, &500u16.to_le_bytes()), Ok(()));
        assert_eq!(d.values.max_torque, 500);
        assert_eq!(write(&mut d, AlState::Op, index::QUICK_STOP_OPTION, 0, &(-1i16).to_le_bytes()), Ok(()));
        assert_eq!(d.values.quick_stop_option, -1);
    }

    #[test]
    fn bad_requests_are_aborted_with_the_standard_codes() {
        let mut d = dict();
        // Abort SDO Transfer is CoE service 2 (SDO request), command 0x80, the request's index:sub.
        let r = upload(&mut d, 0x2000, 3);
        assert_eq!(r, [0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20, 0x80, 0x00, 0x20, 3, 0x00, 0x00, 0x02, 0x06]);
        assert_eq!(abort_code(&upload(&mut d, 0x2000, 0)), Some(SdoAbort::ObjectNotFound.code()));
        assert_eq!(abort_code(&upload(&mut d, 0x1C00, 5)), Some(SdoAbort::SubindexNotFound.code()));
        assert_eq!(write(&mut d, AlState::PreOp, 0x1C00, 3, &[0]), Err(SdoAbort::ReadOnly.code()));
        assert_eq!(abort_code(&upload(&mut d, 0x1018, 9)), Some(SdoAbort::SubindexNotFound.code()));
        assert_eq!(abort_code(&upload(&mut d, 0x60E4, 2)), Some(SdoAbort::SubindexNotFound.code()));
        assert_eq!(write(&mut d, AlState::PreOp, index::STATUSWORD, 0, &[0, 0]), Err(SdoAbort::ReadOnly.code()));
        assert_eq!(
            write(&mut d, AlState::PreOp, index::MODES_OF_OPERATION, 0, &[10, 0]),
            Err(SdoAbort::LengthMismatch.code())
        );
        assert_eq!(
            write(&mut d, AlState::PreOp, index::MODES_OF_OPERATION, 0, &[8]),
            Err(SdoAbort::ValueRangeExceeded.code())
        );
        assert_eq!(write(&mut d, AlState::SafeOp, index::SM2_ASSIGN, 0, &[0]), Err(SdoAbort::DeviceState.code()));
        assert_eq!(write(&mut d, AlState::Op, index::RX_PDO, 0, &[0]), Err(SdoAbort::DeviceState.code()));
        // Complete access and unknown commands.
        assert_eq!(
            abort_code(&sdo(&mut d, AlState::PreOp, 0x50, 0x1C12, 1, [0; 4])),
            Some(SdoAbort::UnsupportedAccess.code())
        );
        assert_eq!(
            abort_code(&sdo(&mut d, AlState::PreOp, 0x60, 0x1C12, 0, [0; 4])),
            Some(SdoAbort::InvalidCommand.code())
        );
        // An abort from the master gets no answer.
        let mut req = [0u8; 16];
        req[..9].copy_from_slice(&[0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20, 0x80]);
        assert_eq!(d.serve(&req, &mut [0; 128], Some(AlState::PreOp), 1), None);
    }

    #[test]
    fn the_abort_codes_are_the_cia_301_values() {
        use SdoAbort::*;
        let codes = [
            (InvalidCommand, 0x0504_0001),
            (OutOfMemory, 0x0504_0005),
            (UnsupportedAccess, 0x0601_0000),
            (ReadOnly, 0x0601_0002),
            (Subindex0NotZero, 0x0601_0003),
            (ObjectNotFound, 0x0602_0000),
            (NotMappable, 0x0604_0041),
            (PdoLengthExceeded, 0x0604_0042),
            (LengthMismatch, 0x0607_0010),
            (SubindexNotFound, 0x0609_0011),
            (ValueRangeExceeded, 0x0609_0030),
            (ValueTooHigh, 0x0609_0031),
            (DeviceState, 0x0800_0022),
        ];
        for (abort, code) in codes {
            assert_eq!(abort.code(), code);
            assert!(abort.to_string().starts_with(&format!("SDO abort {code:#010x}: ")), "{abort}");
        }
        assert_eq!(ObjectNotFound.to_string(), "SDO abort 0x06020000: object does not exist in the object dictionary");
    }

    #[test]
    fn the_pdo_mapping_follows_the_standard_download_protocol() {
        let mut d = dict();
        let map = |e: Entry| e.mapping().to_le_bytes();
        let cw = Entry::new(index::CONTROLWORD, 0, 16);
        // Subindices only with subindex 0 at 0.
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(cw)), Err(SdoAbort::Subindex0NotZero.code()));
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[0]), Ok(()));
        assert!(d.rx.entries().is_empty());
        // Only existing objects, in their direction, at their width.
        let sw = Entry::new(index::STATUSWORD, 0, 16);
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(sw)), Err(SdoAbort::NotMappable.code()));
        let narrow = Entry::new(index::CONTROLWORD, 0, 8);
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(narrow)), Err(SdoAbort::NotMappable.code()));
        let missing = Entry::new(0x2345, 0, 16);
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(missing)), Err(SdoAbort::NotMappable.code()));
        let link = Entry::new(index::ADDITIONAL_POSITION, 1, 32);
        assert_eq!(write(&mut d, AlState::PreOp, index::TX_PDO, 0, &[0]), Ok(()));
        assert_eq!(write(&mut d, AlState::PreOp, index::TX_PDO, 1, &map(link)), Ok(()));
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 1, &map(cw)), Ok(()));
        let mode = Entry::new(index::MODES_OF_OPERATION, 0, 8);
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 2, &map(mode)), Ok(()));
        assert_eq!(
            write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[3]),
            Err(SdoAbort::NotMappable.code()),
            "sub 3 is empty"
        );
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[17]), Err(SdoAbort::ValueTooHigh.code()));
        assert_eq!(write(&mut d, AlState::PreOp, index::RX_PDO, 0, &[2]), Ok(()));
        assert_eq!(d.rx.entries(), &[cw, mode]);
        assert_eq!(d.rx.bytes(), 3);
        assert_eq!(write(&mut d, AlState::PreOp, index::TX_PDO, 0, &[1]), Ok(()));
        assert_eq!(d.tx.entries(), &[link]);
        // Assignment: sub 1 only with sub 0 at 0, only the PDO this device has.
        assert_eq!(
            write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 1, &0x1600u16.to_le_bytes()),
            Err(SdoAbort::Subindex0NotZero.code())
        );
        assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 0, &[0]), Ok(()));
        assert!(d.rx.entries().is_empty(), "unassigned: nothing travels");
        assert_eq!(
            write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 1, &0x1601u16.to_le_bytes()),
            Err(SdoAbort::ValueRangeExceeded.code())
        );
        assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 1, &0x1600u16.to_le_bytes()), Ok(()));
        assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 0, &[2]), Err(SdoAbort::ValueTooHigh.code()));
        assert_eq!(write(&mut d, AlState::PreOp, index::SM2_ASSIGN, 0, &[1]), Ok(()));
        assert_eq!(d.rx.entries(), &[cw, mode]);
        assert_eq!(upload(&mut d, index::RX_PDO, 2)[12..16], mode.mapping().to_le_bytes());
    }

    #[test]
    fn the_mailbox_serves_through_the_sync_manager_buffers() {
        use crate::esc_device::REG_SM0;
        let mut mem = vec![0u8; 0x1_0000];
        let mut d = dict();
        let mut mb = Mailbox::new(128);
        for (n, start) in [(0u16, 0x1000u16), (1, 0x1080)] {
            let b = usize::from(REG_SM0 + 8 * n);
            mem[b..b + 2].copy_from_slice(&start.to_le_bytes());
            mem[b + 2..b + 4].copy_from_slice(&128u16.to_le_bytes());
            mem[b + 6] = 1;
        }
        mem[0x0130] = AlState::PreOp.bits();
        let status = |mb: &mut Mailbox, mem: &mut Vec<u8>, reg: u16| {
            mb.before_read(mem, reg, 1);
            mem[usize::from(reg)]
        };
        assert_eq!(status(&mut mb, &mut mem, 0x080D) & 0x08, 0);
        let req = [0x0a, 0, 0, 0, 0, 0x13, 0x00, 0x20, 0x40, 0x13, 0x1c, 0x00, 0, 0, 0, 0];
        mem[0x1000..0x1010].copy_from_slice(&req);
        // A write that stops short of the last byte does not trigger.
        mb.after_write(&mut mem, 0x1000, 16, &mut d);
        assert!(!mb.pending());
        mb.after_write(&mut mem, 0x1000, 128, &mut d);
        assert!(mb.pending());
        assert_eq!(status(&mut mb, &mut mem, 0x0805) & 0x08, 0, "the request is consumed at once");
        assert_eq!(status(&mut mb, &mut mem, 0x080D) & 0x08, 0x08, "a response waits");
        assert_eq!(&mem[0x1080 + 6..0x1080 + 16], &[0x00, 0x30, 0x4f, 0x13, 0x1c, 0, 1, 0, 0, 0]);
        assert_eq!(mem[0x1085], 0x13, "CoE with the device's counter 1");
        mb.before_read(&mut mem, 0x1080, 128);
        assert_eq!(status(&mut mb, &mut mem, 0x080D) & 0x08, 0, "reading the buffer takes the response");
    }

    #[test]
    fn unsupported_mailbox_types_and_sdo_information_get_error_replies_not_emergencies() {
        let mut d = dict();
        let mut resp = [0u8; 128];
        let mut req = [0u8; 128];
        req[..8].copy_from_slice(&[0x0a, 0, 0, 0, 0, 0x04, 0x00, 0x00]); // FoE
        let n = d.serve(&req, &mut resp, Some(AlState::PreOp), 1).expect("mailbox error");
        assert_eq!(&resp[..n], &[0x04, 0, 0, 0, 0, 0x10, 0x01, 0x00, 0x02, 0x00]);
        req[5] = 0x03;
        req[7] = 0x80; // SDO information
        let n = d.serve(&req, &mut resp, Some(AlState::PreOp), 1).expect("SDO info error");
        assert_eq!(resp[7] >> 4, 8);
        assert_eq!(resp[8], 0x07);
        assert_ne!(resp[7] >> 4, 1, "never an Emergency");
        assert_eq!(n, 16);
    }

    proptest::proptest! {
        #[test]
        fn random_mailbox_requests_never_panic(req in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..160), state in 0u8..16) {
            let mut d = dict();
            let mut resp = [0u8; 128];
            if let Some(n) = d.serve(&req, &mut resp, AlState::from_bits(state), 1) {
                proptest::prop_assert!(n <= resp.len());
                proptest::prop_assert_ne!(resp[7] >> 4, 1);
            }
        }

        #[test]
        fn random_sdo_requests_never_panic(body in proptest::collection::vec(proptest::prelude::any::<u8>(), 8..122), state in 1u8..9) {
            let mut d = dict();
            let mut req = vec![0x0a, 0, 0, 0, 0, 0x03, 0x00, 0x20];
            req.extend_from_slice(&body);
            let mut resp = [0u8; 128];
            if let Some(n) = d.serve(&req, &mut resp, AlState::from_bits(state), 1) {
                proptest::prop_assert!(n <= resp.len());
                proptest::prop_assert!(matches!(resp[8] >> 5, 2..=4));
            }
        }
    }
}
