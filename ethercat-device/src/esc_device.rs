//! The register behaviour of the software EtherCAT device on top of the
//! datagram engine ([`crate::esc`]): the SII EEPROM (its content built from
//! a [`DeviceIdentity`], read through registers 0x0502-0x050F) and the AL
//! state machine (control 0x0120, status 0x0130, status code 0x0134), with the
//! sync-manager checks a transition needs, and the distributed-clocks
//! registers ([`DcClock`]: system time 0x0910, offset 0x0920, port receive
//! times 0x0900, the SYNC0 configuration 0x0981/0x0990/0x09A0 checked on
//! Safe-Op to Op). Pure: the device-local time comes in from outside. Layouts
//! as in `docs/ethercrab-init-notes.md` (sections 2.4, 2.5 and 4).

use crate::esc::Registers;

/// AL control register.
pub const REG_AL_CONTROL: u16 = 0x0120;
/// AL status register.
pub const REG_AL_STATUS: u16 = 0x0130;
/// AL status code register.
pub const REG_AL_STATUS_CODE: u16 = 0x0134;
/// SII control/status register.
pub const REG_SII_CONTROL: u16 = 0x0502;
/// SII address register (word address, 32 bit).
pub const REG_SII_ADDRESS: u16 = 0x0504;
/// SII data register (4 bytes read per command).
pub const REG_SII_DATA: u16 = 0x0508;
/// First sync-manager register block (8 bytes each).
pub const REG_SM0: u16 = 0x0800;

/// Low nibble of the AL control/status registers: the state.
pub const AL_STATE_MASK: u8 = 0x0F;
/// Error indicator (AL status) / error acknowledge (AL control), bit 4.
pub const AL_ERROR_FLAG: u8 = 0x10;

/// AL states (ETG.1000.6), as coded in the low nibble of 0x0120/0x0130.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AlState {
    /// Init (1).
    Init = 1,
    /// Pre-operational: mailbox (2).
    PreOp = 2,
    /// Bootstrap: firmware update (3); not supported, a request is refused.
    Bootstrap = 3,
    /// Safe-operational: inputs (4).
    SafeOp = 4,
    /// Operational: inputs and outputs (8).
    Op = 8,
}

impl AlState {
    /// The state in the low nibble of an AL control/status byte (the error
    /// bit and bits 5-7 ignored); None if the nibble codes no state.
    pub const fn from_bits(bits: u8) -> Option<AlState> {
        match bits & AL_STATE_MASK {
            1 => Some(AlState::Init),
            2 => Some(AlState::PreOp),
            3 => Some(AlState::Bootstrap),
            4 => Some(AlState::SafeOp),
            8 => Some(AlState::Op),
            _ => None,
        }
    }

    /// The register coding (low nibble).
    pub const fn bits(self) -> u8 {
        self as u8
    }

    /// Position on the way up Init (0) → Pre-Op → Safe-Op → Op (3); None
    /// for Bootstrap, which is not on it.
    pub const fn rank(self) -> Option<u8> {
        match self {
            AlState::Init => Some(0),
            AlState::PreOp => Some(1),
            AlState::SafeOp => Some(2),
            AlState::Op => Some(3),
            AlState::Bootstrap => None,
        }
    }
}

/// AL status codes (register 0x0134, ETG.1000.6 table "AL Status Codes") the device raises.
#[repr(u16)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AlStatusCode {
    /// Invalid requested state change (0x0011).
    InvalidStateChange = 0x0011,
    /// Invalid mailbox configuration (0x0016).
    InvalidMailboxConfig = 0x0016,
    /// Sync manager watchdog (0x001B).
    SmWatchdog = 0x001B,
    /// Invalid output configuration: the SM2 process-data sync manager (0x001D).
    InvalidOutputConfig = 0x001D,
    /// Invalid input configuration: the SM3 process-data sync manager (0x001E).
    InvalidInputConfig = 0x001E,
    /// Invalid DC SYNC configuration (0x0030).
    InvalidDcSyncConfig = 0x0030,
}

impl AlStatusCode {
    /// The register value.
    pub const fn code(self) -> u16 {
        self as u16
    }
}

/// Distributed-clocks registers.
pub mod dc {
    /// ESC feature flags (bit 2 DC supported, bit 3 64-bit system time).
    pub const REG_SUPPORT: u16 = 0x0008;
    /// Receive time of port 0 (u32; ports 1-3 follow), latched by a write here.
    pub const REG_PORT_TIMES: u16 = 0x0900;
    /// System time (u64).
    pub const REG_SYSTEM_TIME: u16 = 0x0910;
    /// Local time of the latched frame at the processing unit (u64).
    pub const REG_RECEIVE_TIME_PU: u16 = 0x0918;
    /// System time offset (u64, two's complement).
    pub const REG_OFFSET: u16 = 0x0920;
    /// System time difference (u32, bit 31 = local copy smaller).
    pub const REG_DIFFERENCE: u16 = 0x092C;
    /// Cyclic unit control: bit 0 cyclic operation, bit 1 SYNC0, bit 2 SYNC1.
    pub const REG_ACTIVATION: u16 = 0x0981;
    /// SYNC0 start time (u64, system time).
    pub const REG_START_TIME: u16 = 0x0990;
    /// SYNC0 cycle time (u32, ns).
    pub const REG_SYNC0_CYCLE: u16 = 0x09A0;
}

/// Who the device says it is, and its mailbox and process-data layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceIdentity {
    /// Vendor ID.
    pub vendor_id: u32,
    /// Product code.
    pub product_code: u32,
    /// Revision.
    pub revision: u32,
    /// Serial number.
    pub serial: u32,
    /// Device name (at most 64 bytes).
    pub name: String,
    /// Receive (master → device) mailbox: start address and size, bytes.
    pub mailbox_out: (u16, u16),
    /// Send (device → master) mailbox: start address and size, bytes.
    pub mailbox_in: (u16, u16),
    /// Output process data (RxPDO, SM2) start address.
    pub outputs_at: u16,
    /// Input process data (TxPDO, SM3) start address.
    pub inputs_at: u16,
}

impl Default for DeviceIdentity {
    fn default() -> Self {
        Self {
            vendor_id: 0x0000_0ACE,
            product_code: 0x5EA0_0402,
            revision: 1,
            serial: 1,
            name: "sea software CiA 402 drive".into(),
            mailbox_out: (0x1000, 128),
            mailbox_in: (0x1080, 128),
            outputs_at: 0x1100,
            inputs_at: 0x1180,
        }
    }
}

/// SII category types.
mod category {
    pub const STRINGS: u16 = 10;
    pub const GENERAL: u16 = 30;
    pub const FMMU: u16 = 40;
    pub const SYNC_MANAGER: u16 = 41;
    pub const END: u16 = 0xFFFF;
}

/// The SII EEPROM image (words) of `id`: identity words, mailbox
/// configuration, and the Strings, General, FMMU and SyncManager categories.
pub fn sii_image(id: &DeviceIdentity) -> Vec<u16> {
    let mut w = vec![0u16; 0x40];
    let put32 = |w: &mut Vec<u16>, at: usize, v: u32| {
        w[at] = v as u16;
        w[at + 1] = (v >> 16) as u16;
    };
    put32(&mut w, 0x08, id.vendor_id);
    put32(&mut w, 0x0A, id.product_code);
    put32(&mut w, 0x0C, id.revision);
    put32(&mut w, 0x0E, id.serial);
    w[0x18] = id.mailbox_out.0;
    w[0x19] = id.mailbox_out.1;
    w[0x1A] = id.mailbox_in.0;
    w[0x1B] = id.mailbox_in.1;
    w[0x1C] = 0x0004; // mailbox protocols: CoE
    w[0x3E] = 0x0007; // EEPROM size: (7 + 1) kbit
    w[0x3F] = 0x0001; // version
    let push_category = |w: &mut Vec<u16>, kind: u16, bytes: &[u8]| {
        let mut b = bytes.to_vec();
        if b.len() % 2 == 1 {
            b.push(0);
        }
        w.push(kind);
        w.push((b.len() / 2) as u16);
        w.extend(b.chunks(2).map(|c| u16::from_le_bytes([c[0], c[1]])));
    };
    // Strings: count, then length-prefixed strings; string 1 is the name.
    let name = &id.name.as_bytes()[..id.name.len().min(64)];
    let mut strings = vec![1u8, name.len() as u8];
    strings.extend_from_slice(name);
    push_category(&mut w, category::STRINGS, &strings);
    // General: 9+ words; byte 2 = name string index, byte 5 = CoE details (SDO + PDO assign + PDO config; no SDO info).
    let mut general = [0u8; 32];
    general[2] = 1;
    general[3] = 1;
    general[5] = 0x0D;
    push_category(&mut w, category::GENERAL, &general);
    // FMMU: 0 outputs, 1 inputs, 2 SM status (mailbox), 3 unused.
    push_category(&mut w, category::FMMU, &[1, 2, 3, 0xFF]);
    // SyncManagers: start, length, control, status, enable, usage.
    let sm = |start: u16, len: u16, control: u8, usage: u8| {
        let mut e = [0u8; 8];
        e[0..2].copy_from_slice(&start.to_le_bytes());
        e[2..4].copy_from_slice(&len.to_le_bytes());
        e[4] = control;
        e[6] = 0x01;
        e[7] = usage;
        e
    };
    let mut sms = Vec::new();
    sms.extend_from_slice(&sm(id.mailbox_out.0, id.mailbox_out.1, 0x26, 1));
    sms.extend_from_slice(&sm(id.mailbox_in.0, id.mailbox_in.1, 0x22, 2));
    sms.extend_from_slice(&sm(id.outputs_at, 0, 0x64, 3));
    sms.extend_from_slice(&sm(id.inputs_at, 0, 0x20, 4));
    push_category(&mut w, category::SYNC_MANAGER, &sms);
    w.push(category::END);
    w.push(0);
    w
}

/// One sync manager as the master configured it (register block 0x0800 + 8 n).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncManager {
    /// Physical start address.
    pub start: u16,
    /// Length, bytes.
    pub len: u16,
    /// Enabled (activate register bit 0).
    pub enabled: bool,
}

impl SyncManager {
    /// Whether `[addr, addr + len)` covers the last byte of this sync manager's buffer.
    pub fn covers_last_byte(&self, addr: u16, len: u16) -> bool {
        self.len > 0 && overlaps(addr, len, self.start.wrapping_add(self.len - 1), 1)
    }

    /// Whether `[addr, addr + len)` overlaps this sync manager's buffer.
    pub fn overlaps(&self, addr: u16, len: u16) -> bool {
        overlaps(addr, len, self.start, self.len)
    }
}

/// Whether `[a, a + alen)` and `[b, b + blen)` share a byte (no wrap-around).
pub fn overlaps(a: u16, alen: u16, b: u16, blen: u16) -> bool {
    let (a, alen, b, blen) = (u32::from(a), u32::from(alen), u32::from(b), u32::from(blen));
    a < b + blen && b < a + alen
}

/// Sync manager `n` (0-15) as configured in `mem` (the ESC address space).
pub fn sync_manager(mem: &[u8], n: usize) -> SyncManager {
    let b = REG_SM0 as usize + 8 * n;
    SyncManager {
        start: u16::from_le_bytes([mem[b], mem[b + 1]]),
        len: u16::from_le_bytes([mem[b + 2], mem[b + 3]]),
        enabled: mem[b + 6] & 0x01 != 0,
    }
}

/// The device behaviour behind the registers: SII and AL state machine.
#[derive(Debug, Clone)]
pub struct DeviceRegisters {
    sii: Vec<u16>,
    identity: DeviceIdentity,
    /// Process-data sizes the device expects (outputs, inputs), bytes.
    pd_sizes: (u16, u16),
    /// SYNC0 cycle time Op requires, ns (None: free run allowed).
    sync0_ns: Option<u32>,
}

impl DeviceRegisters {
    /// A device with identity `id` exchanging `outputs` and `inputs` bytes of process data.
    pub fn new(id: DeviceIdentity, outputs: u16, inputs: u16) -> Self {
        Self { sii: sii_image(&id), identity: id, pd_sizes: (outputs, inputs), sync0_ns: None }
    }

    /// The identity the SII holds.
    pub fn identity(&self) -> &DeviceIdentity {
        &self.identity
    }

    /// Change the process-data sizes (outputs, inputs) the next Pre-Op to Safe-Op checks, bytes.
    pub fn set_pd_sizes(&mut self, outputs: u16, inputs: u16) {
        self.pd_sizes = (outputs, inputs);
    }

    /// Require SYNC0 with this cycle time for Safe-Op to Op, ns (None: free run allowed).
    pub fn require_sync0(&mut self, cycle_ns: Option<u32>) {
        self.sync0_ns = cycle_ns;
    }

    /// Drop to `state` with the error indicator and AL status code `code` (a local error).
    pub fn raise(mem: &mut [u8], state: AlState, code: AlStatusCode) {
        Self::set_status(mem, state.bits(), Some(code));
    }

    /// Whether the AL status error indicator is set.
    pub fn in_error(mem: &[u8]) -> bool {
        mem[REG_AL_STATUS as usize] & AL_ERROR_FLAG != 0
    }

    /// Set the power-up register values into `mem` (ESC type, counts, AL state Init, port 0 linked and open).
    pub fn power_up(&self, mem: &mut [u8]) {
        mem[0x0000] = 0x11; // ESC type
        mem[0x0004] = 8; // FMMUs
        mem[0x0005] = 8; // sync managers
        mem[0x0006] = 60; // process RAM, KiB
        mem[REG_AL_STATUS as usize] = AlState::Init.bits();
        // DL status: link on port 0, port 0 open with communication
        // established, ports 1-3 closed (the end of the line). Bit 9 is what
        // SOEM counts as an active port (its topology and DC entry port).
        mem[0x0110..0x0112].copy_from_slice(&0x5610u16.to_le_bytes());
    }

    /// Open port 1 (a SubDevice with a next one on the line): link and
    /// communication on it, its loop open.
    pub fn open_port_1(mem: &mut [u8]) {
        let v = u16::from_le_bytes([mem[0x0110], mem[0x0111]]);
        let v = (v | 0x0020 | 0x0800) & !0x0400;
        mem[0x0110..0x0112].copy_from_slice(&v.to_le_bytes());
    }

    /// The current AL state (low nibble of the status); None if the nibble
    /// codes no state (only a master writing the status register makes one).
    pub fn al_state(mem: &[u8]) -> Option<AlState> {
        AlState::from_bits(mem[REG_AL_STATUS as usize])
    }

    /// Set the AL status to the state nibble `state` (raw: a nibble that
    /// codes no state is kept as it is), with the error indicator and `error`
    /// as the status code, or without (code 0).
    fn set_status(mem: &mut [u8], state: u8, error: Option<AlStatusCode>) {
        let code = error.map_or(0, AlStatusCode::code);
        mem[REG_AL_STATUS as usize] = state | if error.is_some() { AL_ERROR_FLAG } else { 0 };
        mem[REG_AL_STATUS_CODE as usize..REG_AL_STATUS_CODE as usize + 2].copy_from_slice(&code.to_le_bytes());
    }

    /// Why the device refuses to go from `from` to `to`, if it does: one
    /// step up at a time (down is always allowed), the mailbox sync managers
    /// for Pre-Op and above, the process-data ones for Safe-Op and above.
    /// Bootstrap (no rank) is refused as an invalid state change.
    fn refuse(&self, mem: &[u8], from: AlState, to: AlState) -> Option<AlStatusCode> {
        let (Some(f), Some(t)) = (from.rank(), to.rank()) else { return Some(AlStatusCode::InvalidStateChange) };
        if t <= f {
            return None;
        }
        if t > f + 1 {
            return Some(AlStatusCode::InvalidStateChange);
        }
        let id = &self.identity;
        let (out, inp) = (sync_manager(mem, 0), sync_manager(mem, 1));
        if !(out.enabled && inp.enabled && out.start == id.mailbox_out.0 && inp.start == id.mailbox_in.0) {
            return Some(AlStatusCode::InvalidMailboxConfig);
        }
        if matches!(to, AlState::SafeOp | AlState::Op) {
            let (o, i) = (sync_manager(mem, 2), sync_manager(mem, 3));
            let (no, ni) = self.pd_sizes;
            let ok = |sm: SyncManager, n: u16, at: u16| n == 0 || (sm.enabled && sm.len == n && sm.start == at);
            if !ok(o, no, id.outputs_at) {
                return Some(AlStatusCode::InvalidOutputConfig);
            }
            if !ok(i, ni, id.inputs_at) {
                return Some(AlStatusCode::InvalidInputConfig);
            }
        }
        if to == AlState::Op {
            if let Some(cycle) = self.sync0_ns {
                let active = mem[dc::REG_ACTIVATION as usize] & 0x03 == 0x03;
                let c = dc::REG_SYNC0_CYCLE as usize;
                let period = u32::from_le_bytes([mem[c], mem[c + 1], mem[c + 2], mem[c + 3]]);
                if !active || period != cycle {
                    return Some(AlStatusCode::InvalidDcSyncConfig);
                }
            }
        }
        None
    }
}

fn touches(addr: u16, len: u16, reg: u16) -> bool {
    (addr..addr.saturating_add(len)).contains(&reg)
}

impl Registers for DeviceRegisters {
    fn before_read(&mut self, _mem: &mut [u8], _addr: u16, _len: u16) {}

    fn after_write(&mut self, mem: &mut [u8], addr: u16, len: u16) {
        if touches(addr, len, REG_AL_CONTROL) {
            let control = mem[REG_AL_CONTROL as usize];
            let requested = control & AL_STATE_MASK;
            let current = mem[REG_AL_STATUS as usize] & AL_STATE_MASK;
            // The nibbles compare by value (Bootstrap 3 and nibbles that code no state included).
            if Self::in_error(mem) && control & AL_ERROR_FLAG == 0 && requested > current {
                // An error must be acknowledged before going up again.
                return;
            }
            let refused = match (AlState::from_bits(current), AlState::from_bits(requested)) {
                (Some(from), Some(to)) => self.refuse(mem, from, to),
                _ => Some(AlStatusCode::InvalidStateChange),
            };
            match refused {
                Some(code) => Self::set_status(mem, current, Some(code)),
                None => Self::set_status(mem, requested, None),
            }
        }
        if touches(addr, len, REG_SII_CONTROL + 1) {
            let control = u16::from_le_bytes([mem[REG_SII_CONTROL as usize], mem[REG_SII_CONTROL as usize + 1]]);
            if control & 0x0100 != 0 {
                // Read: four bytes from the word address, done at once (never busy).
                let a = REG_SII_ADDRESS as usize;
                let word = u32::from_le_bytes([mem[a], mem[a + 1], mem[a + 2], mem[a + 3]]) as usize;
                for i in 0..2 {
                    let v = self.sii.get(word + i).copied().unwrap_or(0xFFFF);
                    let d = REG_SII_DATA as usize + 2 * i;
                    mem[d..d + 2].copy_from_slice(&v.to_le_bytes());
                }
            }
            // Command done: clear the command, busy and error bits; 4-byte reads.
            let status = control & 0x00BF & !0x0700;
            mem[REG_SII_CONTROL as usize..REG_SII_CONTROL as usize + 2].copy_from_slice(&status.to_le_bytes());
        }
    }
}

/// The distributed clock of the device: the local time comes in with each
/// frame, the system time is local time + offset (0x0920).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DcClock {
    local_ns: u64,
    /// Port 1 open: the frame comes back through it this long after it passed, ns.
    return_ns: Option<u64>,
}

fn u64_at(mem: &[u8], at: u16) -> u64 {
    let a = at as usize;
    let mut b = [0u8; 8];
    b.copy_from_slice(&mem[a..a + 8]);
    u64::from_le_bytes(b)
}

fn put_u64(mem: &mut [u8], at: u16, v: u64) {
    mem[at as usize..at as usize + 8].copy_from_slice(&v.to_le_bytes());
}

impl DcClock {
    /// Set the support flags: DC with a 64-bit system time.
    pub fn power_up(mem: &mut [u8]) {
        mem[dc::REG_SUPPORT as usize] |= 0x0C;
    }

    /// The device-local time of the frame being processed, ns.
    pub fn set_local_time(&mut self, now_ns: u64) {
        self.local_ns = now_ns;
    }

    /// A SubDevice with more of the chain behind port 1: the frame comes back
    /// through port 1 `delay` ns after it passed port 0 (None: the end of the line).
    pub fn set_return_delay(&mut self, delay: Option<u64>) {
        self.return_ns = delay;
    }

    /// The device-local time, ns.
    pub fn local_time(&self) -> u64 {
        self.local_ns
    }

    /// System time = local time + offset, ns.
    pub fn system_time(&self, mem: &[u8]) -> u64 {
        self.local_ns.wrapping_add(u64_at(mem, dc::REG_OFFSET))
    }

    /// Refresh the system time before it is read (also by FRMW).
    pub fn before_read(&mut self, mem: &mut [u8], addr: u16, len: u16) {
        if overlaps(addr, len, dc::REG_SYSTEM_TIME, 8) {
            put_u64(mem, dc::REG_SYSTEM_TIME, self.system_time(mem));
        }
    }

    /// A write to 0x0900 latches the receive times; a write to the system
    /// time is compared with the own copy (0x092C) and does not set it.
    pub fn after_write(&mut self, mem: &mut [u8], addr: u16, len: u16) {
        if overlaps(addr, len, dc::REG_PORT_TIMES, 1) {
            let p = dc::REG_PORT_TIMES as usize;
            mem[p..p + 16].fill(0);
            mem[p..p + 4].copy_from_slice(&(self.local_ns as u32).to_le_bytes());
            if let Some(back) = self.return_ns {
                mem[p + 4..p + 8].copy_from_slice(&(self.local_ns.wrapping_add(back) as u32).to_le_bytes());
            }
            put_u64(mem, dc::REG_RECEIVE_TIME_PU, self.local_ns);
        }
        if overlaps(addr, len, dc::REG_SYSTEM_TIME, 8) {
            let own = self.system_time(mem);
            let received = u64_at(mem, dc::REG_SYSTEM_TIME);
            let diff = own.wrapping_sub(received) as i64;
            let magnitude = diff.unsigned_abs().min(0x7FFF_FFFF) as u32;
            let v = if diff < 0 { magnitude | 0x8000_0000 } else { magnitude };
            let d = dc::REG_DIFFERENCE as usize;
            mem[d..d + 4].copy_from_slice(&v.to_le_bytes());
            put_u64(mem, dc::REG_SYSTEM_TIME, own);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::esc::Esc;

    fn device(outputs: u16, inputs: u16) -> (Esc, DeviceRegisters) {
        let regs = DeviceRegisters::new(DeviceIdentity::default(), outputs, inputs);
        let mut esc = Esc::new();
        regs.power_up(esc.memory_mut());
        (esc, regs)
    }

    fn write(d: &mut (Esc, DeviceRegisters), addr: u16, bytes: &[u8]) {
        let (esc, regs) = d;
        esc.memory_mut()[addr as usize..addr as usize + bytes.len()].copy_from_slice(bytes);
        regs.after_write(esc.memory_mut(), addr, bytes.len() as u16);
    }

    fn sii_read(d: &mut (Esc, DeviceRegisters), word: u32) -> [u16; 2] {
        let mut req = vec![0x00, 0x01];
        req.extend_from_slice(&word.to_le_bytes());
        write(d, REG_SII_CONTROL, &req);
        let m = d.0.memory();
        assert_eq!(u16::from_le_bytes([m[0x502], m[0x503]]) & 0x8000, 0, "never busy");
        [u16::from_le_bytes([m[0x508], m[0x509]]), u16::from_le_bytes([m[0x50A], m[0x50B]])]
    }

    #[test]
    fn the_sii_image_holds_the_identity_and_well_formed_categories() {
        let id = DeviceIdentity::default();
        let w = sii_image(&id);
        assert_eq!((w[0x08] as u32) | (w[0x09] as u32) << 16, id.vendor_id);
        assert_eq!((w[0x0A] as u32) | (w[0x0B] as u32) << 16, id.product_code);
        assert_eq!(w[0x1C], 4, "CoE");
        // Walk the categories the way a master does.
        let mut at = 0x40;
        let mut seen = Vec::new();
        while w[at] != 0xFFFF {
            seen.push((w[at], w[at + 1]));
            at += 2 + w[at + 1] as usize;
        }
        let kinds: Vec<u16> = seen.iter().map(|(k, _)| *k).collect();
        assert_eq!(kinds, vec![10, 30, 40, 41]);
        assert!(seen.iter().find(|(k, _)| *k == 30).unwrap().1 >= 9, "General has at least 9 words");
        assert_eq!(seen.iter().find(|(k, _)| *k == 41).unwrap().1, 16, "four 8-byte SM entries");
    }

    #[test]
    fn the_sii_is_read_through_the_registers() {
        let mut d = device(8, 16);
        let id = DeviceIdentity::default();
        assert_eq!(sii_read(&mut d, 0x08), [id.vendor_id as u16, (id.vendor_id >> 16) as u16]);
        assert_eq!(sii_read(&mut d, 0x18), [0x1000, 128]);
        assert_eq!(sii_read(&mut d, 0x7FFF), [0xFFFF, 0xFFFF], "beyond the image: erased");
    }

    fn set_sm(d: &mut (Esc, DeviceRegisters), n: u16, start: u16, len: u16) {
        let mut b = [0u8; 8];
        b[0..2].copy_from_slice(&start.to_le_bytes());
        b[2..4].copy_from_slice(&len.to_le_bytes());
        b[6] = 1;
        write(d, REG_SM0 + 8 * n, &b);
    }

    /// Write the AL control byte `control`: the AL status byte and status code after.
    fn control(d: &mut (Esc, DeviceRegisters), control: u8) -> (u8, u16) {
        write(d, REG_AL_CONTROL, &[control, 0]);
        let m = d.0.memory();
        (m[0x130], u16::from_le_bytes([m[0x134], m[0x135]]))
    }

    /// Request `state`, with the error acknowledge if `ack`.
    fn request(d: &mut (Esc, DeviceRegisters), state: AlState, ack: bool) -> (u8, u16) {
        control(d, state.bits() | if ack { AL_ERROR_FLAG } else { 0 })
    }

    /// The AL status byte and status code of `state` with the error `code` (None: no error).
    fn status(state: AlState, code: Option<AlStatusCode>) -> (u8, u16) {
        (state.bits() | if code.is_some() { AL_ERROR_FLAG } else { 0 }, code.map_or(0, AlStatusCode::code))
    }

    #[test]
    fn the_al_enums_have_the_register_codings() {
        use AlState::*;
        let states = [(Init, 1), (PreOp, 2), (Bootstrap, 3), (SafeOp, 4), (Op, 8)];
        for (state, bits) in states {
            assert_eq!(state.bits(), bits);
            assert_eq!(AlState::from_bits(bits), Some(state));
            assert_eq!(AlState::from_bits(bits | AL_ERROR_FLAG | 0xE0), Some(state), "low nibble only");
        }
        for bits in [0, 5, 6, 7, 9, 0x0F] {
            assert_eq!(AlState::from_bits(bits), None);
        }
        assert_eq!(AL_ERROR_FLAG, 0x10);
        let codes = [
            (AlStatusCode::InvalidStateChange, 0x0011),
            (AlStatusCode::InvalidMailboxConfig, 0x0016),
            (AlStatusCode::SmWatchdog, 0x001B),
            (AlStatusCode::InvalidOutputConfig, 0x001D),
            (AlStatusCode::InvalidInputConfig, 0x001E),
            (AlStatusCode::InvalidDcSyncConfig, 0x0030),
        ];
        for (code, value) in codes {
            assert_eq!(code.code(), value);
        }
    }

    #[test]
    fn the_dl_status_shows_port_0_open_with_communication_and_the_others_closed() {
        let d = device(8, 16);
        let status = d.0.u16_at(0x0110);
        assert_eq!(status & 0x00F0, 0x0010, "physical link on port 0 only");
        assert_eq!(status & 0x0300, 0x0200, "port 0 open, communication established");
        assert_eq!(status & 0xFC00, 0x5400, "ports 1-3 closed, no communication");
    }

    #[test]
    fn the_al_state_machine_checks_the_sync_managers_on_the_way_up() {
        use AlState::*;
        use AlStatusCode::*;
        let mut d = device(8, 16);
        assert_eq!(DeviceRegisters::al_state(d.0.memory()), Some(Init));
        // No mailbox configured: Pre-Op refused with the mailbox code and the error bit.
        assert_eq!(request(&mut d, PreOp, false), status(Init, Some(InvalidMailboxConfig)));
        assert_eq!(status(Init, Some(InvalidMailboxConfig)), (0x11, 0x0016), "the register bytes");
        set_sm(&mut d, 0, 0x1000, 128);
        set_sm(&mut d, 1, 0x1080, 128);
        // Still in error until acknowledged.
        assert_eq!(request(&mut d, PreOp, false).0, Init.bits() | AL_ERROR_FLAG);
        assert_eq!(request(&mut d, PreOp, true), status(PreOp, None));
        // Skipping Safe-Op is refused.
        assert_eq!(request(&mut d, Op, false).1, InvalidStateChange.code());
        request(&mut d, PreOp, true);
        // Process-data sync managers must match the sizes.
        assert_eq!(request(&mut d, SafeOp, true).1, InvalidOutputConfig.code());
        set_sm(&mut d, 2, 0x1100, 8);
        set_sm(&mut d, 3, 0x1180, 16);
        assert_eq!(request(&mut d, SafeOp, true), status(SafeOp, None));
        assert_eq!(request(&mut d, Op, false), (0x08, 0));
        // Down is always allowed.
        assert_eq!(request(&mut d, Init, false), status(Init, None));
    }

    #[test]
    fn bootstrap_and_nibbles_that_code_no_state_are_invalid_state_changes() {
        use AlState::*;
        let mut d = device(8, 16);
        assert_eq!(request(&mut d, Bootstrap, false), (0x11, 0x0011));
        assert_eq!(control(&mut d, 0x10), (0x11, 0x0011), "acknowledge with nibble 0");
        set_sm(&mut d, 0, 0x1000, 128);
        set_sm(&mut d, 1, 0x1080, 128);
        assert_eq!(request(&mut d, PreOp, true), (0x02, 0));
        for nibble in [3, 5, 0x0F] {
            assert_eq!(control(&mut d, nibble | AL_ERROR_FLAG), (0x12, 0x0011), "nibble {nibble}");
        }
        // In error, an unacknowledged request above the current nibble is ignored, one below refused.
        DeviceRegisters::raise(d.0.memory_mut(), PreOp, AlStatusCode::SmWatchdog);
        assert_eq!(request(&mut d, Bootstrap, false), (0x12, 0x001B));
        assert_eq!(control(&mut d, 0), (0x12, 0x0011));
    }

    #[test]
    fn the_process_data_sizes_and_the_dc_sync_are_checked_with_their_own_codes() {
        use AlState::*;
        use AlStatusCode::*;
        let mut d = device(4, 18);
        d.1.require_sync0(Some(500_000));
        set_sm(&mut d, 0, 0x1000, 128);
        set_sm(&mut d, 1, 0x1080, 128);
        assert_eq!(request(&mut d, PreOp, false), status(PreOp, None));
        set_sm(&mut d, 2, 0x1100, 4);
        set_sm(&mut d, 3, 0x1180, 16);
        assert_eq!(request(&mut d, SafeOp, false).1, InvalidInputConfig.code());
        d.1.set_pd_sizes(4, 16);
        assert_eq!(request(&mut d, SafeOp, true), status(SafeOp, None));
        // Op needs SYNC0 active at the configured cycle time.
        assert_eq!(request(&mut d, Op, false), status(SafeOp, Some(InvalidDcSyncConfig)));
        write(&mut d, dc::REG_SYNC0_CYCLE, &1_000_000u64.to_le_bytes());
        write(&mut d, dc::REG_ACTIVATION, &[0x03]);
        assert_eq!(request(&mut d, Op, true).1, InvalidDcSyncConfig.code());
        write(&mut d, dc::REG_SYNC0_CYCLE, &500_000u64.to_le_bytes());
        assert_eq!(request(&mut d, Op, true), status(Op, None));
        // A local error (the watchdog) drops to Safe-Op with the code until acknowledged.
        DeviceRegisters::raise(d.0.memory_mut(), SafeOp, SmWatchdog);
        assert_eq!(request(&mut d, Op, false), (0x14, 0x001B));
        assert_eq!(request(&mut d, SafeOp, true), status(SafeOp, None));
    }

    #[test]
    fn the_distributed_clock_runs_on_the_local_time_plus_the_offset() {
        let mut mem = vec![0u8; 0x1_0000];
        DcClock::power_up(&mut mem);
        assert_eq!(u16::from_le_bytes([mem[8], mem[9]]) & 0x0C, 0x0C, "DC, 64 bit");
        let mut clock = DcClock::default();
        clock.set_local_time(5_000);
        // Latch: port 0 and the processing unit get the local time.
        clock.after_write(&mut mem, dc::REG_PORT_TIMES, 4);
        assert_eq!(&mem[0x900..0x904], &5_000u32.to_le_bytes());
        assert_eq!(u64_at(&mem, dc::REG_RECEIVE_TIME_PU), 5_000);
        // Offset written by the master: system time = local + offset.
        put_u64(&mut mem, dc::REG_OFFSET, 1_000_000_000);
        clock.set_local_time(7_000);
        clock.before_read(&mut mem, dc::REG_SYSTEM_TIME, 8);
        assert_eq!(u64_at(&mem, dc::REG_SYSTEM_TIME), 1_000_007_000);
        // A write of the system time (another device's, by FRMW) sets the difference only.
        put_u64(&mut mem, dc::REG_SYSTEM_TIME, 1_000_007_100);
        clock.after_write(&mut mem, dc::REG_SYSTEM_TIME, 8);
        assert_eq!(u64_at(&mem, dc::REG_SYSTEM_TIME), 1_000_007_000);
        assert_eq!(&mem[0x92C..0x930], &(100u32 | 0x8000_0000).to_le_bytes(), "local copy smaller by 100 ns");
    }

    #[test]
    fn frmw_reads_the_reference_clock_through_the_engine() {
        use crate::esc::{process_frame, Registers};
        struct Clocked(DcClock);
        impl Registers for Clocked {
            fn before_read(&mut self, mem: &mut [u8], addr: u16, len: u16) {
                self.0.before_read(mem, addr, len);
            }
            fn after_write(&mut self, mem: &mut [u8], addr: u16, len: u16) {
                self.0.after_write(mem, addr, len);
            }
        }
        let mut clock = DcClock::default();
        clock.set_local_time(123_456_789);
        let mut esc = Esc::new();
        esc.memory_mut()[0x10..0x12].copy_from_slice(&0x1000u16.to_le_bytes());
        let mut ring = [(esc, Clocked(clock))];
        // FRMW ADP 0x1000 ADO 0x0910, 8 bytes.
        let mut f = vec![0xff; 6];
        f.extend_from_slice(&[0x10; 6]);
        f.extend_from_slice(&[0x88, 0xA4, 20, 0x10, 0x0E, 0, 0x00, 0x10, 0x10, 0x09, 8, 0, 0, 0]);
        f.extend_from_slice(&[0; 10]);
        assert_eq!(process_frame(&mut ring, &mut f), Ok(1));
        assert_eq!(&f[26..34], &123_456_789u64.to_le_bytes());
        assert_eq!(u16::from_le_bytes([f[34], f[35]]), 1);
    }
}
