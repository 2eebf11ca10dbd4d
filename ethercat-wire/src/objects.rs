//! CiA 402 objects and the process image both ends of the EtherCAT link
//! agree on: the object indices, the PDO entries (`index:sub` and bit
//! length, the 32-bit mapping value of 0x16xx/0x1Axx) and the packing of
//! the cyclic values into the process-data bytes, in mapping order, little
//! endian. The master packs outputs and unpacks inputs, the software device
//! the other way round; both use [`pack`] and [`unpack`].

/// Object indices (CiA 301 / CiA 402).
pub mod index {
    /// Device type.
    pub const DEVICE_TYPE: u16 = 0x1000;
    /// Manufacturer device name.
    pub const DEVICE_NAME: u16 = 0x1008;
    /// Identity (vendor, product, revision, serial).
    pub const IDENTITY: u16 = 0x1018;
    /// RxPDO (outputs) mapping, first.
    pub const RX_PDO: u16 = 0x1600;
    /// TxPDO (inputs) mapping, first.
    pub const TX_PDO: u16 = 0x1A00;
    /// Sync manager communication types (ETG.1000.6; sub n = the type of SM n - 1).
    pub const SM_COMM_TYPE: u16 = 0x1C00;
    /// Sync manager 2 (outputs) PDO assignment.
    pub const SM2_ASSIGN: u16 = 0x1C12;
    /// Sync manager 3 (inputs) PDO assignment.
    pub const SM3_ASSIGN: u16 = 0x1C13;
    /// Error code (u16).
    pub const ERROR_CODE: u16 = 0x603F;
    /// Controlword (u16).
    pub const CONTROLWORD: u16 = 0x6040;
    /// Statusword (u16).
    pub const STATUSWORD: u16 = 0x6041;
    /// Quick-stop option code (i16).
    pub const QUICK_STOP_OPTION: u16 = 0x605A;
    /// Fault reaction option code (i16).
    pub const FAULT_REACTION_OPTION: u16 = 0x605E;
    /// Modes of operation (i8).
    pub const MODES_OF_OPERATION: u16 = 0x6060;
    /// Modes of operation display (i8).
    pub const MODES_DISPLAY: u16 = 0x6061;
    /// Position actual value (i32, counts).
    pub const POSITION_ACTUAL: u16 = 0x6064;
    /// Velocity actual value (i32, velocity units).
    pub const VELOCITY_ACTUAL: u16 = 0x606C;
    /// Target torque (i16, per mille of the rated torque).
    pub const TARGET_TORQUE: u16 = 0x6071;
    /// Max torque (u16, per mille of the rated torque).
    pub const MAX_TORQUE: u16 = 0x6072;
    /// Motor rated torque (u32, mN m).
    pub const RATED_TORQUE: u16 = 0x6076;
    /// Torque actual value (i16, per mille of the rated torque).
    pub const TORQUE_ACTUAL: u16 = 0x6077;
    /// Additional position actual value (CiA 402-2; sub 1 = the second encoder, i32 counts).
    pub const ADDITIONAL_POSITION: u16 = 0x60E4;
}

/// One mapped object: `index:sub` and its width in bits (8, 16 or 32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Entry {
    /// Object index.
    pub index: u16,
    /// Subindex.
    pub sub: u8,
    /// Width, bits.
    pub bits: u8,
}

impl Entry {
    /// An entry of `bits` bits at `index:sub`.
    pub const fn new(index: u16, sub: u8, bits: u8) -> Self {
        Self { index, sub, bits }
    }

    /// The mapping value written to a PDO mapping object: `index << 16 | sub << 8 | bits`.
    pub const fn mapping(self) -> u32 {
        (self.index as u32) << 16 | (self.sub as u32) << 8 | self.bits as u32
    }

    /// The entry a mapping value describes.
    pub const fn from_mapping(v: u32) -> Self {
        Self { index: (v >> 16) as u16, sub: (v >> 8) as u8, bits: v as u8 }
    }

    /// Width, bytes.
    pub const fn bytes(self) -> usize {
        self.bits as usize / 8
    }
}

/// Total width of `entries`, bytes.
pub fn image_bytes(entries: &[Entry]) -> usize {
    entries.iter().map(|e| e.bytes()).sum()
}

/// Write each entry's value (`value(entry)`, truncated to its width) into
/// `buf` in mapping order, little endian. Entries past the end of `buf` are skipped.
pub fn pack(entries: &[Entry], buf: &mut [u8], mut value: impl FnMut(Entry) -> i64) {
    let mut at = 0;
    for &e in entries {
        let n = e.bytes();
        if let Some(dst) = buf.get_mut(at..at + n) {
            dst.copy_from_slice(&value(e).to_le_bytes()[..n]);
        }
        at += n;
    }
}

/// Read each entry from `buf` in mapping order (sign-extended for `signed(entry)`)
/// and hand it to `take`. Entries past the end of `buf` are skipped.
pub fn unpack(entries: &[Entry], buf: &[u8], signed: impl Fn(Entry) -> bool, mut take: impl FnMut(Entry, i64)) {
    let mut at = 0;
    for &e in entries {
        let n = e.bytes();
        if let Some(src) = buf.get(at..at + n) {
            let mut raw = [0u8; 8];
            raw[..n].copy_from_slice(src);
            let mut v = i64::from_le_bytes(raw);
            if signed(e) && n < 8 {
                let shift = 64 - 8 * n as u32;
                v = (v << shift) >> shift;
            }
            take(e, v);
        }
        at += n;
    }
}

/// Whether a CiA 402 object of the cyclic set is signed (the others are unsigned).
pub fn is_signed(e: Entry) -> bool {
    !matches!(e.index, index::CONTROLWORD | index::STATUSWORD | index::ERROR_CODE)
}

/// The cyclic outputs of one cycle (master to drive).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Outputs {
    /// Controlword 0x6040.
    pub controlword: u16,
    /// Target torque 0x6071, per mille of the rated torque.
    pub target_torque: i16,
}

/// The cyclic inputs of one cycle (drive to master).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Inputs {
    /// Statusword 0x6041.
    pub statusword: u16,
    /// Motor position 0x6064, counts.
    pub position: i32,
    /// Motor velocity 0x606C, velocity units.
    pub velocity: i32,
    /// Torque actual 0x6077, per mille of the rated torque.
    pub torque: i16,
    /// Link encoder (the configured object), counts.
    pub link_position: i32,
    /// Error code 0x603F.
    pub error_code: u16,
}

/// The PDO layout: which objects travel, in which order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessImage {
    /// RxPDO mapping object (0x16xx).
    pub rx_pdo: u16,
    /// TxPDO mapping object (0x1Axx).
    pub tx_pdo: u16,
    /// Outputs, in order.
    pub rx: Vec<Entry>,
    /// Inputs, in order.
    pub tx: Vec<Entry>,
    /// The link-encoder entry among the inputs.
    pub link: Entry,
}

impl ProcessImage {
    /// The CST layout: controlword and target torque out; statusword,
    /// position, velocity, torque, the link encoder `link` and the error code in.
    pub fn cst(rx_pdo: u16, tx_pdo: u16, link: Entry) -> Self {
        use index::*;
        Self {
            rx_pdo,
            tx_pdo,
            rx: vec![Entry::new(CONTROLWORD, 0, 16), Entry::new(TARGET_TORQUE, 0, 16)],
            tx: vec![
                Entry::new(STATUSWORD, 0, 16),
                Entry::new(POSITION_ACTUAL, 0, 32),
                Entry::new(VELOCITY_ACTUAL, 0, 32),
                Entry::new(TORQUE_ACTUAL, 0, 16),
                link,
                Entry::new(ERROR_CODE, 0, 16),
            ],
            link,
        }
    }

    /// Output bytes.
    pub fn rx_bytes(&self) -> usize {
        image_bytes(&self.rx)
    }

    /// Input bytes.
    pub fn tx_bytes(&self) -> usize {
        image_bytes(&self.tx)
    }

    /// Master side: the output bytes of `o`.
    pub fn pack_outputs(&self, o: &Outputs, buf: &mut [u8]) {
        pack(&self.rx, buf, |e| match e.index {
            index::CONTROLWORD => i64::from(o.controlword),
            index::TARGET_TORQUE => i64::from(o.target_torque),
            _ => 0,
        });
    }

    /// Master side: the inputs in `buf`.
    pub fn unpack_inputs(&self, buf: &[u8]) -> Inputs {
        let mut i = Inputs::default();
        let link = self.link;
        unpack(&self.tx, buf, is_signed, |e, v| match e.index {
            _ if e == link => i.link_position = v as i32,
            index::STATUSWORD => i.statusword = v as u16,
            index::POSITION_ACTUAL => i.position = v as i32,
            index::VELOCITY_ACTUAL => i.velocity = v as i32,
            index::TORQUE_ACTUAL => i.torque = v as i16,
            index::ERROR_CODE => i.error_code = v as u16,
            _ => {}
        });
        i
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapping_values_are_the_standard_ones() {
        let e = Entry::new(index::TARGET_TORQUE, 0, 16);
        assert_eq!(e.mapping(), 0x6071_0010);
        assert_eq!(Entry::from_mapping(0x60E4_0120), Entry::new(0x60E4, 1, 32));
    }

    #[test]
    fn the_image_round_trips_signed_and_unsigned_values() {
        let img = ProcessImage::cst(index::RX_PDO, index::TX_PDO, Entry::new(index::ADDITIONAL_POSITION, 1, 32));
        assert_eq!((img.rx_bytes(), img.tx_bytes()), (4, 18));
        let mut out = [0u8; 4];
        img.pack_outputs(&Outputs { controlword: 0x000F, target_torque: -321 }, &mut out);
        assert_eq!(out, [0x0F, 0x00, 0xBF, 0xFE]);
        let want = Inputs {
            statusword: 0x8637,
            position: -70_000,
            velocity: 123_456,
            torque: -1000,
            link_position: i32::MIN,
            error_code: 0xFF10,
        };
        let mut buf = [0u8; 18];
        pack(&img.tx, &mut buf, |e| match e.index {
            index::STATUSWORD => i64::from(want.statusword),
            index::POSITION_ACTUAL => i64::from(want.position),
            index::VELOCITY_ACTUAL => i64::from(want.velocity),
            index::TORQUE_ACTUAL => i64::from(want.torque),
            index::ADDITIONAL_POSITION => i64::from(want.link_position),
            index::ERROR_CODE => i64::from(want.error_code),
            _ => 0,
        });
        assert_eq!(img.unpack_inputs(&buf), want);
    }
}
