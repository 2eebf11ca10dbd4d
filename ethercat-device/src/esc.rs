//! The datagram engine of a software EtherCAT SubDevice controller (ESC):
//! the bottom layer of the software EtherCAT device of issue 6. Pure: a
//! frame goes in, is answered in place (as a real ESC does while the frame
//! passes through it) and comes out; no clock, no sockets.
//!
//! It implements the EtherCAT frame layout (Ethernet II, ethertype 0x88A4,
//! 11-bit length + type 1 header, datagrams chained by the "more follows"
//! bit), the addressing modes (auto-increment, configured station address
//! 0x0010, broadcast, logical through the FMMUs at 0x0600), the working
//! counter rules (read +1, write +1, read-write +3; logical +1 for a read
//! mapping and +2 for a write mapping hit) and the source-MAC marking a
//! processed frame carries. The device behaviour behind the registers (AL
//! state machine, SII EEPROM, mailboxes, process data) plugs in through
//! [`Registers`] hooks. Layout facts as in `docs/ethercrab-init-notes.md`.

use thiserror::Error;

pub use ethercat_wire::link::ETHERTYPE;
/// Size of the ESC address space (registers and process RAM), bytes.
pub const MEMORY_SIZE: usize = 0x1_0000;
/// Configured station address register.
pub const REG_STATION_ADDRESS: u16 = 0x0010;
/// First FMMU register block (16 bytes each).
pub const REG_FMMU0: u16 = 0x0600;
/// FMMUs this ESC has.
pub const FMMU_COUNT: usize = 8;

/// Datagram commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cmd {
    /// No operation.
    Nop,
    /// Auto-increment physical read.
    Aprd,
    /// Auto-increment physical write.
    Apwr,
    /// Auto-increment physical read-write.
    Aprw,
    /// Configured-address physical read.
    Fprd,
    /// Configured-address physical write.
    Fpwr,
    /// Configured-address physical read-write.
    Fprw,
    /// Broadcast read.
    Brd,
    /// Broadcast write.
    Bwr,
    /// Broadcast read-write.
    Brw,
    /// Logical read.
    Lrd,
    /// Logical write.
    Lwr,
    /// Logical read-write.
    Lrw,
    /// Auto-increment read, multiple write.
    Armw,
    /// Configured read, multiple write.
    Frmw,
}

impl Cmd {
    /// Decode a command byte.
    pub fn from_u8(b: u8) -> Option<Cmd> {
        Some(match b {
            0x00 => Cmd::Nop,
            0x01 => Cmd::Aprd,
            0x02 => Cmd::Apwr,
            0x03 => Cmd::Aprw,
            0x04 => Cmd::Fprd,
            0x05 => Cmd::Fpwr,
            0x06 => Cmd::Fprw,
            0x07 => Cmd::Brd,
            0x08 => Cmd::Bwr,
            0x09 => Cmd::Brw,
            0x0A => Cmd::Lrd,
            0x0B => Cmd::Lwr,
            0x0C => Cmd::Lrw,
            0x0D => Cmd::Armw,
            0x0E => Cmd::Frmw,
            _ => return None,
        })
    }
}

/// A frame the engine cannot answer (it is passed on unchanged).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameError {
    /// Shorter than an Ethernet and EtherCAT header.
    #[error("frame of {0} bytes is too short")]
    Short(usize),
    /// Not ethertype 0x88A4.
    #[error("ethertype {0:#06x} is not EtherCAT")]
    NotEtherCat(u16),
    /// EtherCAT header type is not 1 (datagrams).
    #[error("EtherCAT header type {0} is not 1 (datagrams)")]
    Type(u16),
    /// A datagram runs past the frame.
    #[error("datagram at byte {0} runs past the end of the frame")]
    Truncated(usize),
    /// An unknown command byte.
    #[error("unknown datagram command {0:#04x}")]
    Command(u8),
}

/// What the device does when the master touches its registers.
pub trait Registers {
    /// Before `len` bytes at `addr` are read into a datagram (refresh status registers).
    fn before_read(&mut self, mem: &mut [u8], addr: u16, len: u16);
    /// After `len` bytes at `addr` were written from a datagram (act on control registers).
    fn after_write(&mut self, mem: &mut [u8], addr: u16, len: u16);
    /// After a logical datagram (LRD, LWR, LRW) went through this device's
    /// FMMUs; `read_hit`/`write_hit` say whether a read/write mapping matched.
    /// The place for process-data behaviour that must not change what the
    /// same datagram reads (the inputs read by exchange k are the ones
    /// computed after exchange k - 1).
    fn after_logical(&mut self, _mem: &mut [u8], _read_hit: bool, _write_hit: bool) {}
}

/// No behaviour behind the registers: plain memory.
#[derive(Debug, Clone, Copy, Default)]
pub struct PlainMemory;

impl Registers for PlainMemory {
    fn before_read(&mut self, _: &mut [u8], _: u16, _: u16) {}
    fn after_write(&mut self, _: &mut [u8], _: u16, _: u16) {}
}

/// One software ESC: its address space.
#[derive(Clone)]
pub struct Esc {
    mem: Vec<u8>,
}

impl std::fmt::Debug for Esc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Esc").field("station_address", &self.station_address()).finish()
    }
}

impl Default for Esc {
    fn default() -> Self {
        Self::new()
    }
}

/// One FMMU's configuration (register block at 0x0600 + 16 i).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Fmmu {
    logical: u32,
    len: u16,
    physical: u16,
    read: bool,
    write: bool,
    active: bool,
}

impl Esc {
    /// An ESC with all memory zero.
    pub fn new() -> Self {
        Self { mem: vec![0; MEMORY_SIZE] }
    }

    /// The whole address space.
    pub fn memory(&self) -> &[u8] {
        &self.mem
    }

    /// The whole address space, mutable (for the device behind it).
    pub fn memory_mut(&mut self) -> &mut [u8] {
        &mut self.mem
    }

    /// A little-endian u16 register.
    pub fn u16_at(&self, addr: u16) -> u16 {
        let a = addr as usize;
        u16::from_le_bytes([self.mem[a], self.mem[(a + 1) % MEMORY_SIZE]])
    }

    /// The configured station address.
    pub fn station_address(&self) -> u16 {
        self.u16_at(REG_STATION_ADDRESS)
    }

    fn fmmu(&self, i: usize) -> Fmmu {
        let b = REG_FMMU0 as usize + 16 * i;
        let m = &self.mem[b..b + 16];
        Fmmu {
            logical: u32::from_le_bytes([m[0], m[1], m[2], m[3]]),
            len: u16::from_le_bytes([m[4], m[5]]),
            physical: u16::from_le_bytes([m[8], m[9]]),
            read: m[11] & 0x01 != 0,
            write: m[11] & 0x02 != 0,
            active: m[12] & 0x01 != 0,
        }
    }

    /// Read `data.len()` bytes at `addr` into `data`.
    fn read(&mut self, regs: &mut impl Registers, addr: u16, data: &mut [u8]) {
        regs.before_read(&mut self.mem, addr, data.len() as u16);
        for (i, d) in data.iter_mut().enumerate() {
            *d = self.mem[(addr as usize + i) % MEMORY_SIZE];
        }
    }

    /// OR `data.len()` bytes at `addr` into `data` (broadcast reads).
    fn read_or(&mut self, regs: &mut impl Registers, addr: u16, data: &mut [u8]) {
        regs.before_read(&mut self.mem, addr, data.len() as u16);
        for (i, d) in data.iter_mut().enumerate() {
            *d |= self.mem[(addr as usize + i) % MEMORY_SIZE];
        }
    }

    fn write(&mut self, regs: &mut impl Registers, addr: u16, data: &[u8]) {
        for (i, d) in data.iter().enumerate() {
            self.mem[(addr as usize + i) % MEMORY_SIZE] = *d;
        }
        regs.after_write(&mut self.mem, addr, data.len() as u16);
    }

    /// A logical datagram over `[logical, logical + data.len())`: the working-counter increment.
    fn logical(&mut self, regs: &mut impl Registers, cmd: Cmd, logical: u32, data: &mut [u8]) -> u16 {
        let (mut read_hit, mut write_hit) = (false, false);
        for i in 0..FMMU_COUNT {
            let f = self.fmmu(i);
            if !f.active || f.len == 0 {
                continue;
            }
            let start = logical.max(f.logical);
            let end = (logical as u64 + data.len() as u64).min(f.logical as u64 + f.len as u64);
            if (start as u64) >= end {
                continue;
            }
            let n = (end - start as u64) as usize;
            let at_data = (start - logical) as usize;
            let phys = f.physical.wrapping_add((start - f.logical) as u16);
            if f.read && matches!(cmd, Cmd::Lrd | Cmd::Lrw) {
                self.read(regs, phys, &mut data[at_data..at_data + n]);
                read_hit = true;
            }
            if f.write && matches!(cmd, Cmd::Lwr | Cmd::Lrw) {
                self.write(regs, phys, &data[at_data..at_data + n]);
                write_hit = true;
            }
        }
        regs.after_logical(&mut self.mem, read_hit, write_hit);
        match cmd {
            Cmd::Lrw => u16::from(read_hit) + 2 * u16::from(write_hit),
            Cmd::Lwr => u16::from(write_hit),
            _ => u16::from(read_hit),
        }
    }

    /// Read-write in place: `data` gets the old content, the memory the new one (no allocation).
    fn exchange(&mut self, regs: &mut impl Registers, addr: u16, data: &mut [u8], or_old: bool) {
        regs.before_read(&mut self.mem, addr, data.len() as u16);
        for (i, d) in data.iter_mut().enumerate() {
            let m = &mut self.mem[(addr as usize + i) % MEMORY_SIZE];
            let old = *m;
            *m = *d;
            *d = if or_old { *d | old } else { old };
        }
        regs.after_write(&mut self.mem, addr, data.len() as u16);
    }
}

/// Answer one EtherCAT frame in place as it passes through `devices` in ring
/// order (each with the behaviour behind its registers). Returns the number
/// of datagrams processed.
pub fn process_frame<R: Registers>(devices: &mut [(Esc, R)], frame: &mut [u8]) -> Result<usize, FrameError> {
    if frame.len() < 16 {
        return Err(FrameError::Short(frame.len()));
    }
    let ethertype = u16::from_be_bytes([frame[12], frame[13]]);
    if ethertype != ETHERTYPE {
        return Err(FrameError::NotEtherCat(ethertype));
    }
    let header = u16::from_le_bytes([frame[14], frame[15]]);
    if header >> 12 != 1 {
        return Err(FrameError::Type(header >> 12));
    }
    let end = (16 + (header & 0x07FF) as usize).min(frame.len());
    let mut at = 16;
    let mut count = 0;
    loop {
        if at + 12 > end {
            return Err(FrameError::Truncated(at));
        }
        let cmd = Cmd::from_u8(frame[at]).ok_or(FrameError::Command(frame[at]))?;
        let flags = u16::from_le_bytes([frame[at + 6], frame[at + 7]]);
        let len = (flags & 0x07FF) as usize;
        let more = flags & 0x8000 != 0;
        let data_at = at + 10;
        if data_at + len + 2 > end {
            return Err(FrameError::Truncated(at));
        }
        let mut wkc = u16::from_le_bytes([frame[data_at + len], frame[data_at + len + 1]]);
        let (head, rest) = frame.split_at_mut(data_at);
        let data = &mut rest[..len];
        let address = &mut head[at + 2..at + 6];
        for (esc, regs) in devices.iter_mut() {
            wkc = wkc.wrapping_add(datagram(esc, regs, cmd, address, data));
        }
        frame[data_at + len..data_at + len + 2].copy_from_slice(&wkc.to_le_bytes());
        count += 1;
        at = data_at + len + 2;
        if !more {
            break;
        }
    }
    // A processed frame carries a locally administered source address.
    frame[6] |= 0x02;
    Ok(count)
}

/// Call `f(command byte, working counter)` for each datagram of an
/// EtherCAT frame, in order; stops silently at the first malformed one.
pub fn for_each_datagram(frame: &mut [u8], mut f: impl FnMut(u8, &mut u16)) {
    if frame.len() < 16 || u16::from_be_bytes([frame[12], frame[13]]) != ETHERTYPE {
        return;
    }
    let header = u16::from_le_bytes([frame[14], frame[15]]);
    let end = (16 + (header & 0x07FF) as usize).min(frame.len());
    let mut at = 16;
    while at + 12 <= end {
        let flags = u16::from_le_bytes([frame[at + 6], frame[at + 7]]);
        let wkc_at = at + 10 + (flags & 0x07FF) as usize;
        if wkc_at + 2 > end {
            return;
        }
        let mut wkc = u16::from_le_bytes([frame[wkc_at], frame[wkc_at + 1]]);
        f(frame[at], &mut wkc);
        frame[wkc_at..wkc_at + 2].copy_from_slice(&wkc.to_le_bytes());
        if flags & 0x8000 == 0 {
            return;
        }
        at = wkc_at + 2;
    }
}

/// One device's part of one datagram; returns its working-counter increment.
fn datagram(esc: &mut Esc, regs: &mut impl Registers, cmd: Cmd, address: &mut [u8], data: &mut [u8]) -> u16 {
    let adp = u16::from_le_bytes([address[0], address[1]]);
    let ado = u16::from_le_bytes([address[2], address[3]]);
    let bump_adp = |address: &mut [u8]| address[..2].copy_from_slice(&adp.wrapping_add(1).to_le_bytes());
    match cmd {
        Cmd::Nop => 0,
        Cmd::Aprd | Cmd::Apwr | Cmd::Aprw | Cmd::Armw => {
            bump_adp(address);
            if adp != 0 {
                // Not addressed; ARMW writes to every later device.
                if cmd == Cmd::Armw {
                    esc.write(regs, ado, data);
                    return 1;
                }
                return 0;
            }
            physical(esc, regs, cmd, ado, data)
        }
        Cmd::Fprd | Cmd::Fpwr | Cmd::Fprw | Cmd::Frmw => {
            if adp != esc.station_address() {
                if cmd == Cmd::Frmw {
                    esc.write(regs, ado, data);
                    return 1;
                }
                return 0;
            }
            physical(esc, regs, cmd, ado, data)
        }
        Cmd::Brd => {
            bump_adp(address);
            esc.read_or(regs, ado, data);
            1
        }
        Cmd::Bwr => {
            bump_adp(address);
            esc.write(regs, ado, data);
            1
        }
        Cmd::Brw => {
            bump_adp(address);
            esc.exchange(regs, ado, data, true);
            3
        }
        Cmd::Lrd | Cmd::Lwr | Cmd::Lrw => {
            let logical = u32::from_le_bytes([address[0], address[1], address[2], address[3]]);
            esc.logical(regs, cmd, logical, data)
        }
    }
}

/// An addressed physical datagram.
fn physical(esc: &mut Esc, regs: &mut impl Registers, cmd: Cmd, ado: u16, data: &mut [u8]) -> u16 {
    match cmd {
        Cmd::Aprd | Cmd::Fprd | Cmd::Armw | Cmd::Frmw => {
            esc.read(regs, ado, data);
            1
        }
        Cmd::Apwr | Cmd::Fpwr => {
            esc.write(regs, ado, data);
            1
        }
        _ => {
            // Read-write: the old content comes back, the new one is stored.
            esc.exchange(regs, ado, data, false);
            3
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame with the given datagrams `(cmd, adp or logical, ado, data)`.
    fn frame(datagrams: &[(u8, u32, u16, Vec<u8>)]) -> Vec<u8> {
        let mut body = Vec::new();
        for (i, (cmd, addr, ado, data)) in datagrams.iter().enumerate() {
            body.push(*cmd);
            body.push(i as u8);
            if matches!(*cmd, 0x0A..=0x0C) {
                body.extend_from_slice(&addr.to_le_bytes());
            } else {
                body.extend_from_slice(&(*addr as u16).to_le_bytes());
                body.extend_from_slice(&ado.to_le_bytes());
            }
            let more = if i + 1 < datagrams.len() { 0x8000 } else { 0 };
            body.extend_from_slice(&(data.len() as u16 | more).to_le_bytes());
            body.extend_from_slice(&[0, 0]);
            body.extend_from_slice(data);
            body.extend_from_slice(&[0, 0]);
        }
        let mut f = vec![0xff; 6];
        f.extend_from_slice(&[0x10; 6]);
        f.extend_from_slice(&[0x88, 0xA4]);
        f.extend_from_slice(&((body.len() as u16) | 0x1000).to_le_bytes());
        f.extend_from_slice(&body);
        f
    }

    /// (data, wkc) of datagram `n` of a processed frame.
    fn result(f: &[u8], n: usize) -> (Vec<u8>, u16) {
        let mut at = 16;
        for i in 0.. {
            let len = (u16::from_le_bytes([f[at + 6], f[at + 7]]) & 0x7FF) as usize;
            if i == n {
                let data = f[at + 10..at + 10 + len].to_vec();
                return (data, u16::from_le_bytes([f[at + 10 + len], f[at + 11 + len]]));
            }
            at += 12 + len;
        }
        unreachable!()
    }

    fn ring(n: usize) -> Vec<(Esc, PlainMemory)> {
        (0..n).map(|_| (Esc::new(), PlainMemory)).collect()
    }

    #[test]
    fn the_reference_frame_layout_is_answered_in_place() {
        // FPWR 0x5678:0x1234, 3 bytes (the example of the notes).
        let mut f = frame(&[(0x05, 0x5678, 0x1234, vec![0xaa, 0xbb, 0xcc])]);
        assert_eq!(
            &f[14..],
            &[0x0f, 0x10, 0x05, 0x00, 0x78, 0x56, 0x34, 0x12, 0x03, 0x00, 0x00, 0x00, 0xaa, 0xbb, 0xcc, 0x00, 0x00]
        );
        let mut devices = ring(1);
        devices[0].0.memory_mut()[0x10..0x12].copy_from_slice(&0x5678u16.to_le_bytes());
        assert_eq!(process_frame(&mut devices, &mut f), Ok(1));
        assert_eq!(result(&f, 0).1, 1);
        assert_eq!(&devices[0].0.memory()[0x1234..0x1237], &[0xaa, 0xbb, 0xcc]);
        assert_eq!(f[6], 0x12, "processed frames carry a locally administered source address");
    }

    #[test]
    fn auto_increment_addresses_the_device_at_the_position_and_counts_the_ring() {
        let mut devices = ring(3);
        // APWR position 1 (ADP = 0 - 1): the second device gets station address 0x1001.
        let mut f = frame(&[(0x02, 0xFFFF, 0x0010, vec![0x01, 0x10]), (0x07, 0, 0x0000, vec![0, 0])]);
        assert_eq!(process_frame(&mut devices, &mut f), Ok(2));
        assert_eq!(result(&f, 0).1, 1);
        assert_eq!(devices[1].0.station_address(), 0x1001);
        assert_eq!(devices[0].0.station_address(), 0);
        assert_eq!(result(&f, 1).1, 3, "a broadcast read counts every device");
        // Configured-address read of the second one only.
        let mut f = frame(&[(0x04, 0x1001, 0x0010, vec![0, 0])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0), (vec![0x01, 0x10], 1));
        // Nobody at 0x2000: working counter stays 0.
        let mut f = frame(&[(0x04, 0x2000, 0x0010, vec![0, 0])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0).1, 0);
    }

    #[test]
    fn read_write_returns_the_old_content_and_counts_three() {
        let mut devices = ring(1);
        devices[0].0.memory_mut()[0x0120] = 0x01;
        let mut f = frame(&[(0x03, 0, 0x0120, vec![0x02])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0), (vec![0x01], 3));
        assert_eq!(devices[0].0.memory()[0x0120], 0x02);
    }

    #[test]
    fn logical_datagrams_go_through_the_fmmus() {
        let mut devices = ring(1);
        let esc = &mut devices[0].0;
        // FMMU0: logical 0x100..0x104 -> physical 0x1100, write (outputs); FMMU1: 0x104..0x108 <- 0x1180, read.
        let cfg = |logical: u32, len: u16, phys: u16, kind: u8| {
            let mut b = [0u8; 16];
            b[0..4].copy_from_slice(&logical.to_le_bytes());
            b[4..6].copy_from_slice(&len.to_le_bytes());
            b[8..10].copy_from_slice(&phys.to_le_bytes());
            b[11] = kind;
            b[12] = 1;
            b
        };
        esc.memory_mut()[0x600..0x610].copy_from_slice(&cfg(0x100, 4, 0x1100, 2));
        esc.memory_mut()[0x610..0x620].copy_from_slice(&cfg(0x104, 4, 0x1180, 1));
        esc.memory_mut()[0x1180..0x1184].copy_from_slice(&[9, 8, 7, 6]);
        let mut f = frame(&[(0x0C, 0x100, 0, vec![1, 2, 3, 4, 0, 0, 0, 0])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0), (vec![1, 2, 3, 4, 9, 8, 7, 6], 3), "LRW: read +1, write +2");
        assert_eq!(&devices[0].0.memory()[0x1100..0x1104], &[1, 2, 3, 4]);
        let mut f = frame(&[(0x0A, 0x104, 0, vec![0; 4])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0), (vec![9, 8, 7, 6], 1), "LRD");
        let mut f = frame(&[(0x0B, 0x100, 0, vec![5; 4])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0).1, 1, "LWR");
        let mut f = frame(&[(0x0A, 0x200, 0, vec![0; 4])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0).1, 0, "outside every FMMU");
    }

    #[test]
    fn configured_read_multiple_write_distributes_the_first_devices_value() {
        let mut devices = ring(3);
        for (i, (esc, _)) in devices.iter_mut().enumerate() {
            esc.memory_mut()[0x10..0x12].copy_from_slice(&(0x1000 + i as u16).to_le_bytes());
            esc.memory_mut()[0x910] = 10 * (i as u8 + 1);
        }
        let mut f = frame(&[(0x0E, 0x1000, 0x0910, vec![0; 1])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 0), (vec![10], 3));
        assert!(devices.iter().all(|(e, _)| e.memory()[0x910] == 10));
    }

    #[test]
    fn bad_frames_are_refused() {
        let mut devices = ring(1);
        assert_eq!(process_frame(&mut devices, &mut [0u8; 10]), Err(FrameError::Short(10)));
        let mut f = frame(&[(0x01, 0, 0, vec![0])]);
        f[12] = 0x08;
        f[13] = 0x00;
        assert_eq!(process_frame(&mut devices, &mut f), Err(FrameError::NotEtherCat(0x0800)));
        let mut f = frame(&[(0x01, 0, 0, vec![0])]);
        f[16] = 0x55;
        assert_eq!(process_frame(&mut devices, &mut f), Err(FrameError::Command(0x55)));
        let mut f = frame(&[(0x01, 0, 0, vec![0; 8])]);
        f.truncate(f.len() - 4);
        assert!(matches!(process_frame(&mut devices, &mut f), Err(FrameError::Truncated(_))));
    }

    #[test]
    fn register_hooks_see_reads_and_writes() {
        #[derive(Default)]
        struct Al(Vec<(char, u16, u16)>);
        impl Registers for Al {
            fn before_read(&mut self, mem: &mut [u8], addr: u16, len: u16) {
                self.0.push(('r', addr, len));
                mem[0x0130] = mem[0x0120]; // AL status follows AL control
            }
            fn after_write(&mut self, _: &mut [u8], addr: u16, len: u16) {
                self.0.push(('w', addr, len));
            }
        }
        let mut devices = vec![(Esc::new(), Al::default())];
        let mut f = frame(&[(0x02, 0, 0x0120, vec![0x02]), (0x01, 0, 0x0130, vec![0])]);
        process_frame(&mut devices, &mut f).unwrap();
        assert_eq!(result(&f, 1), (vec![0x02], 1));
        assert_eq!(devices[0].1 .0, vec![('w', 0x0120, 1), ('r', 0x0130, 1)]);
    }
}
