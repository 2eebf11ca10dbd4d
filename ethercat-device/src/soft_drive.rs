//! The software EtherCAT device: a CiA 402 servo drive in cyclic
//! synchronous torque mode with the simulated SEA plant behind it, answering
//! EtherCAT frames in place ([`SoftDevice::answer`]). It puts together the
//! datagram engine ([`crate::esc`]), the SII and AL state machine and the
//! distributed clock ([`crate::esc_device`]), the CoE mailbox and object
//! dictionary ([`crate::coe`]), the drive state machine
//! ([`crate::cia402_drive::Drive`]) and [`SimPlant`], plus fault injection
//! ([`Faults`]). Pure: no clock, no I/O; the device-local time comes in with
//! each frame. [`SoftDevice::chain`] makes a line of such drives, one plant
//! each, answering one frame in the order of the chain (the faults act on
//! every one).
//!
//! The device is frame-triggered: every process-data exchange (a logical
//! datagram through its FMMUs in Safe-Op or Op) advances the plant by exactly
//! one period T (`timing.sample_period_s`), whatever the wall-clock time
//! between frames. Within exchange k the master reads the inputs computed
//! after exchange k - 1 (x(t_k)); the outputs it writes in exchange k are
//! applied over the following period, then the inputs for exchange k + 1 are
//! measured. In Safe-Op the outputs are ignored and the plant runs with zero
//! torque. No output write for [`WATCHDOG_NS`] of device time in Op trips
//! the sync-manager watchdog: Safe-Op with the error indicator and AL status
//! code 0x001B, and a drive fault with error code [`ERROR_WATCHDOG`].

use std::f64::consts::TAU;

use sea_core::Config;

use ethercat_wire::cia402::{self, State};

use crate::cia402_drive::Drive;
use crate::coe::{self, Dictionary, Direction, DriveObjects, Mailbox, Pdo};
use crate::esc::{self, Cmd, Esc, Registers};
use crate::esc_device::{
    overlaps, sync_manager, AlState, AlStatusCode, DcClock, DeviceIdentity, DeviceRegisters, AL_STATE_MASK,
    REG_AL_CONTROL, REG_AL_STATUS,
};
use ethercat_wire::objects::{index, is_signed, pack, unpack, Entry, ProcessImage};
use plant::SimPlant;

/// Sync-manager (process data) watchdog time, ns of device time.
pub const WATCHDOG_NS: u64 = 100_000_000;
/// Error code (0x603F) of the watchdog drive fault.
pub const ERROR_WATCHDOG: u16 = 0x8130;
/// Error code (0x603F) of an injected fault given without a code.
pub const ERROR_GENERIC: u16 = 0x1000;

/// Faults to inject. Counters count down as they act; "every n-th" counts
/// from the first frame (drops: every EtherCAT frame received; working
/// counter errors: every frame carrying a logical datagram). 0 = off.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Faults {
    /// Drop this many of the next frames (no reply at all; the device never sees them).
    pub drop_next: u32,
    /// Drop every n-th frame.
    pub drop_every: u32,
    /// Answer this many of the next process-data frames with a working counter one too low on their logical datagrams.
    pub wkc_error_next: u32,
    /// Wrong working counter on every n-th process-data frame.
    pub wkc_error_every: u32,
    /// A present drive fault with its error code (0x603F): the drive goes to
    /// Fault at the next exchange and leaves it only on a fault-reset edge
    /// after this is cleared.
    pub drive_fault: Option<u16>,
}

fn every(n: u32, count: u64) -> bool {
    n > 0 && count.is_multiple_of(u64::from(n))
}

/// Drive units per SI unit.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Scaling {
    rated_nm: f64,
    motor_counts_per_rev: f64,
    velocity_units_per_rad_s: f64,
    link_counts_per_rev: f64,
}

/// `x` rounded, wrapping to i32 (encoder counts).
fn wrap_i32(x: f64) -> i32 {
    x.round().rem_euclid(4_294_967_296.0) as u64 as u32 as i32
}

/// Everything behind the ESC registers.
#[derive(Debug, Clone)]
struct Behaviour {
    regs: DeviceRegisters,
    dc: DcClock,
    mailbox: Mailbox,
    dict: Dictionary,
    drive: Drive,
    drive_quick_stop_option: i16,
    plant: SimPlant,
    scaling: Scaling,
    outputs_at: usize,
    inputs_at: usize,
    injected: Option<u16>,
    outputs_written: bool,
    last_output_ns: u64,
    watchdog_tripped: bool,
    exchanges: u64,
    applied_nm: f64,
}

/// The value of an input entry.
fn input_value(v: &DriveObjects, link: (u16, u8), e: Entry) -> i64 {
    if (e.index, e.sub) == link {
        return v.link_position.into();
    }
    match e.index {
        index::STATUSWORD => v.statusword.into(),
        index::POSITION_ACTUAL => v.position.into(),
        index::VELOCITY_ACTUAL => v.velocity.into(),
        index::TORQUE_ACTUAL => v.torque_actual.into(),
        index::ERROR_CODE => v.error_code.into(),
        index::MODES_DISPLAY => v.mode.into(),
        _ => 0,
    }
}

/// Store an output entry.
fn set_output(v: &mut DriveObjects, e: Entry, x: i64) {
    match e.index {
        index::CONTROLWORD => v.controlword = x as u16,
        index::TARGET_TORQUE => v.target_torque = x as i16,
        index::MODES_OF_OPERATION => v.mode = x as i8,
        index::MAX_TORQUE => v.max_torque = x as u16,
        _ => {}
    }
}

impl Behaviour {
    fn al_state(mem: &[u8]) -> Option<AlState> {
        DeviceRegisters::al_state(mem)
    }

    /// The watchdog fault holds until the AL error is acknowledged.
    fn watchdog_fault(&mut self, mem: &[u8]) -> bool {
        if self.watchdog_tripped && !DeviceRegisters::in_error(mem) {
            self.watchdog_tripped = false;
        }
        self.watchdog_tripped
    }

    /// One drive cycle with `controlword`; latches and clears the error code.
    fn step_drive(&mut self, mem: &[u8], controlword: u16) {
        let watchdog = self.watchdog_fault(mem);
        let fault = self.injected.is_some() || watchdog;
        let wanted = self.dict.values.quick_stop_option;
        if wanted != self.drive_quick_stop_option
            && matches!(self.drive.state(), State::NotReadyToSwitchOn | State::SwitchOnDisabled)
        {
            // The option takes effect where no motion depends on it.
            self.drive = Drive::new(wanted);
            self.drive.step(0, false);
            self.drive_quick_stop_option = wanted;
        }
        let before = self.drive.state();
        let statusword = self.drive.step(controlword, fault);
        let after = self.drive.state();
        let v = &mut self.dict.values;
        if after == State::FaultReactionActive && before != after {
            v.error_code = self.injected.or(watchdog.then_some(ERROR_WATCHDOG)).unwrap_or(ERROR_GENERIC);
        }
        if before == State::Fault && after != State::Fault {
            v.error_code = 0;
        }
        v.statusword = statusword;
    }

    /// The torque the drive applies now, N m.
    fn torque_nm(&self, op: bool) -> f64 {
        let v = &self.dict.values;
        if !(op && self.drive.torque_enabled() && v.mode == cia402::MODE_CST) {
            return 0.0;
        }
        let max = i32::from(v.max_torque.min(i16::MAX as u16));
        let permille = i32::from(v.target_torque).clamp(-max, max);
        f64::from(permille) / 1000.0 * self.scaling.rated_nm
    }

    /// One process-data exchange: outputs in (Op), drive and plant one period, inputs out.
    fn exchange(&mut self, mem: &mut [u8], op: bool) {
        if op {
            let Dictionary { rx, values, .. } = &mut self.dict;
            let n = rx.bytes();
            if let Some(buf) = mem.get(self.outputs_at..self.outputs_at + n) {
                unpack(rx.entries(), buf, is_signed, |e, x| set_output(values, e, x));
            }
        }
        let controlword = if op { self.dict.values.controlword } else { 0 };
        self.step_drive(mem, controlword);
        let u = self.torque_nm(op);
        self.applied_nm = self.plant.step(u).u_nm;
        self.exchanges += 1;
        self.measure();
        self.pack_inputs(mem);
    }

    /// Sample the plant into the input objects.
    fn measure(&mut self) {
        let s = self.plant.measure();
        let k = self.scaling;
        let v = &mut self.dict.values;
        v.position = wrap_i32(s.q1_rad / TAU * k.motor_counts_per_rev);
        v.velocity = (s.dq1_rad_s * k.velocity_units_per_rad_s).round() as i32;
        v.torque_actual = (self.applied_nm / k.rated_nm * 1000.0).round() as i16;
        v.link_position = wrap_i32(s.q2_rad / TAU * k.link_counts_per_rev);
    }

    /// Write the input objects into the SM3 buffer.
    fn pack_inputs(&self, mem: &mut [u8]) {
        let tx = &self.dict.tx;
        let (v, link) = (&self.dict.values, self.dict.identity.link);
        if let Some(buf) = mem.get_mut(self.inputs_at..self.inputs_at + tx.bytes()) {
            pack(tx.entries(), buf, |e| input_value(v, link, e));
        }
    }

    /// Start of a frame: trip the watchdog if the outputs are overdue in Op.
    fn check_watchdog(&mut self, mem: &mut [u8]) {
        let overdue = self.dc.local_time().saturating_sub(self.last_output_ns) > WATCHDOG_NS;
        if Self::al_state(mem) == Some(AlState::Op) && self.dict.rx.bytes() > 0 && overdue {
            DeviceRegisters::raise(mem, AlState::SafeOp, AlStatusCode::SmWatchdog);
            self.watchdog_tripped = true;
            self.on_al_change(mem, AlState::Op, AlState::SafeOp);
        }
    }

    fn on_al_change(&mut self, mem: &mut [u8], from: AlState, to: AlState) {
        if to == AlState::Init {
            self.mailbox.reset();
        }
        if from == AlState::PreOp && to == AlState::SafeOp {
            self.measure();
            self.pack_inputs(mem);
        }
        if to == AlState::Op {
            self.last_output_ns = self.dc.local_time();
        }
        if from == AlState::Op {
            // Out of Op the outputs are gone: disable (or fault) at once.
            self.step_drive(mem, 0);
            self.pack_inputs(mem);
        }
    }
}

impl Registers for Behaviour {
    fn before_read(&mut self, mem: &mut [u8], addr: u16, len: u16) {
        self.dc.before_read(mem, addr, len);
        self.mailbox.before_read(mem, addr, len);
    }

    fn after_write(&mut self, mem: &mut [u8], addr: u16, len: u16) {
        if overlaps(addr, len, REG_AL_CONTROL, 1) {
            let before = Self::al_state(mem);
            self.regs.set_pd_sizes(self.dict.rx.bytes() as u16, self.dict.tx.bytes() as u16);
            self.regs.after_write(mem, addr, len);
            let after = Self::al_state(mem);
            // A status nibble that codes no state stays (every request from it is refused).
            if let (Some(from), Some(to)) = (before, after) {
                if from != to {
                    self.on_al_change(mem, from, to);
                }
            }
        } else {
            self.regs.after_write(mem, addr, len);
        }
        self.dc.after_write(mem, addr, len);
        self.mailbox.after_write(mem, addr, len, &mut self.dict);
        let sm2 = sync_manager(mem, 2);
        if sm2.enabled && sm2.overlaps(addr, len) {
            self.outputs_written = true;
            self.last_output_ns = self.dc.local_time();
        }
    }

    fn after_logical(&mut self, mem: &mut [u8], read_hit: bool, write_hit: bool) {
        // Safe-Op and Op exchange process data; a status nibble that codes
        // no state (only the master writing it makes one) counts by its value.
        let nibble = mem[REG_AL_STATUS as usize] & AL_STATE_MASK;
        if (read_hit || write_hit) && nibble >= AlState::SafeOp.bits() {
            self.exchange(mem, Self::al_state(mem) == Some(AlState::Op));
        }
        self.outputs_written = false;
    }
}

/// The software EtherCAT device: a chain of SubDevices (one for
/// [`SoftDevice::new`]), each a drive with its own plant, answering every
/// frame in the order of the chain (auto-increment addressing, working
/// counters and logical process data along it, as on a real line).
#[derive(Debug, Clone)]
pub struct SoftDevice {
    ring: Vec<(Esc, Behaviour)>,
    faults: Faults,
    frames: u64,
    pd_frames: u64,
}

/// Device time a frame takes from one SubDevice of the chain to the next, ns
/// (what the distributed clocks' propagation delays see).
pub const HOP_NS: u64 = 100;

impl SoftDevice {
    /// A device built from `config.drive.ethercat` (identity, scaling, PDO
    /// objects, DC requirement), `config.plant` and `config.timing`, in Init,
    /// with the CST mapping of [`ProcessImage::cst`].
    pub fn new(config: &Config) -> Self {
        Self::chain(std::slice::from_ref(config))
    }

    /// A chain of SubDevices, one per config in order (the first is next to
    /// the master; an empty slice gives one of `Config::default()`). Every
    /// one but the last has its port 1 open to the next.
    pub fn chain(configs: &[Config]) -> Self {
        let default = [Config::default()];
        let configs = if configs.is_empty() { &default[..] } else { configs };
        let n = configs.len();
        let ring = configs
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let (mut esc, mut b) = Self::build(c);
                if i + 1 < n {
                    DeviceRegisters::open_port_1(esc.memory_mut());
                    b.dc.set_return_delay(Some(2 * HOP_NS * (n - 1 - i) as u64));
                }
                (esc, b)
            })
            .collect();
        Self { ring, faults: Faults::default(), frames: 0, pd_frames: 0 }
    }

    /// One SubDevice of `config`, in Init.
    fn build(config: &Config) -> (Esc, Behaviour) {
        let e = &config.drive.ethercat;
        let mut identity = DeviceIdentity::default();
        if e.vendor_id != 0 {
            identity.vendor_id = e.vendor_id;
        }
        if e.product_code != 0 {
            identity.product_code = e.product_code;
        }
        let link = Entry::new(e.link_encoder_index, e.link_encoder_subindex, 32);
        let image = ProcessImage::cst(e.rx_pdo_index, e.tx_pdo_index, link);
        let rx = Pdo::new(image.rx_pdo, Direction::Rx, &image.rx);
        let tx = Pdo::new(image.tx_pdo, Direction::Tx, &image.tx);
        let values = DriveObjects {
            max_torque: e.max_torque_permille,
            quick_stop_option: e.quick_stop_option,
            fault_reaction_option: e.fault_reaction_option,
            ..DriveObjects::default()
        };
        let dict_identity = coe::Identity {
            vendor_id: identity.vendor_id,
            product_code: identity.product_code,
            revision: identity.revision,
            serial: identity.serial,
            name: identity.name.clone(),
            rated_torque_mnm: (e.rated_torque_nm.abs() * 1000.0).round() as u32,
            link: (link.index, link.sub),
        };
        let dict = Dictionary::new(dict_identity, values, rx, tx);
        let mut regs = DeviceRegisters::new(identity.clone(), dict.rx.bytes() as u16, dict.tx.bytes() as u16);
        let period_ns = u32::try_from(config.timing.period_ns()).unwrap_or(u32::MAX);
        regs.require_sync0(e.distributed_clocks.then_some(period_ns));
        let mut esc = Esc::new();
        regs.power_up(esc.memory_mut());
        DcClock::power_up(esc.memory_mut());
        // Initialisation is done at power-up: Switch on disabled.
        let mut drive = Drive::new(e.quick_stop_option);
        let statusword = drive.step(0, false);
        let values = DriveObjects { statusword, ..dict.values };
        let dict = Dictionary { values, ..dict };
        let behaviour = Behaviour {
            regs,
            dc: DcClock::default(),
            mailbox: Mailbox::new(usize::from(identity.mailbox_out.1)),
            dict,
            drive,
            drive_quick_stop_option: e.quick_stop_option,
            plant: SimPlant::new(&config.plant, config.timing.sample_period_s),
            scaling: Scaling {
                rated_nm: e.rated_torque_nm,
                motor_counts_per_rev: e.motor_counts_per_rev,
                velocity_units_per_rad_s: e.velocity_units_per_rad_s,
                link_counts_per_rev: e.link_counts_per_rev,
            },
            outputs_at: usize::from(identity.outputs_at),
            inputs_at: usize::from(identity.inputs_at),
            injected: None,
            outputs_written: false,
            last_output_ns: 0,
            watchdog_tripped: false,
            exchanges: 0,
            applied_nm: 0.0,
        };
        (esc, behaviour)
    }

    /// Answer one Ethernet II frame (as the master sent it, without FCS) in
    /// place at device-local time `now_ns`; the reply carries the
    /// locally-administered source MAC (byte 6 |= 0x02). Returns false when
    /// there is no reply: not EtherCAT, malformed, an already processed frame
    /// (source MAC bit 0x02 set) or an injected drop.
    pub fn answer(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        if frame.len() < 16 || frame[12..14] != esc::ETHERTYPE.to_be_bytes() || frame[6] & 0x02 != 0 {
            return false;
        }
        self.frames += 1;
        if self.faults.drop_next > 0 {
            self.faults.drop_next -= 1;
            return false;
        }
        if every(self.faults.drop_every, self.frames) {
            return false;
        }
        for (i, (esc, b)) in self.ring.iter_mut().enumerate() {
            b.dc.set_local_time(now_ns + i as u64 * HOP_NS);
            b.injected = self.faults.drive_fault;
            b.check_watchdog(esc.memory_mut());
        }
        if esc::process_frame(&mut self.ring, frame).is_err() {
            return false;
        }
        self.inject_wkc_error(frame);
        true
    }

    fn inject_wkc_error(&mut self, frame: &mut [u8]) {
        let logical = |c: u8| matches!(Cmd::from_u8(c), Some(Cmd::Lrd | Cmd::Lwr | Cmd::Lrw));
        let mut has_logical = false;
        esc::for_each_datagram(frame, |c, _| has_logical |= logical(c));
        if !has_logical {
            return;
        }
        self.pd_frames += 1;
        let corrupt = if self.faults.wkc_error_next > 0 {
            self.faults.wkc_error_next -= 1;
            true
        } else {
            every(self.faults.wkc_error_every, self.pd_frames)
        };
        if corrupt {
            esc::for_each_datagram(frame, |c, wkc| {
                if logical(c) {
                    *wkc = wkc.wrapping_sub(1);
                }
            });
        }
    }

    /// The faults to inject.
    pub fn faults_mut(&mut self) -> &mut Faults {
        &mut self.faults
    }

    /// The faults being injected.
    pub fn faults(&self) -> &Faults {
        &self.faults
    }

    /// AL state (None: the status register codes no state).
    pub fn al_state(&self) -> Option<AlState> {
        DeviceRegisters::al_state(self.ring[0].0.memory())
    }

    /// AL status register 0x0130 (state and error indicator bit 4).
    pub fn al_status(&self) -> u16 {
        self.ring[0].0.u16_at(REG_AL_STATUS)
    }

    /// AL status code 0x0134 (0 = no error).
    pub fn al_status_code(&self) -> u16 {
        self.ring[0].0.u16_at(crate::esc_device::REG_AL_STATUS_CODE)
    }

    /// The CiA 402 state of the drive.
    pub fn cia402_state(&self) -> State {
        self.ring[0].1.drive.state()
    }

    /// The drive objects (what the last exchange read and reported).
    pub fn objects(&self) -> &DriveObjects {
        &self.ring[0].1.dict.values
    }

    /// The current RxPDO (outputs) and TxPDO (inputs) entries.
    pub fn mapping(&self) -> (&[Entry], &[Entry]) {
        let d = &self.ring[0].1.dict;
        (d.rx.entries(), d.tx.entries())
    }

    /// The simulated plant (the truth behind the encoders).
    pub fn plant(&self) -> &SimPlant {
        &self.ring[0].1.plant
    }

    /// Torque applied over the last period, N m.
    pub fn applied_torque_nm(&self) -> f64 {
        self.ring[0].1.applied_nm
    }

    /// Process-data exchanges so far (= plant periods simulated).
    pub fn exchanges(&self) -> u64 {
        self.ring[0].1.exchanges
    }

    /// The ESC address space (registers and process RAM).
    pub fn memory(&self) -> &[u8] {
        self.ring[0].0.memory()
    }

    /// SubDevices in the chain.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// Whether the chain is empty (never).
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// AL state of SubDevice `i` of the chain (None: no such device, or no state coded).
    pub fn al_state_at(&self, i: usize) -> Option<AlState> {
        self.ring.get(i).and_then(|(esc, _)| DeviceRegisters::al_state(esc.memory()))
    }

    /// The CiA 402 state of SubDevice `i`'s drive.
    pub fn cia402_state_at(&self, i: usize) -> Option<State> {
        self.ring.get(i).map(|(_, b)| b.drive.state())
    }

    /// The simulated plant of SubDevice `i`.
    pub fn plant_at(&self, i: usize) -> Option<&SimPlant> {
        self.ring.get(i).map(|(_, b)| &b.plant)
    }

    /// Torque SubDevice `i` applied over the last period, N m.
    pub fn applied_torque_nm_at(&self, i: usize) -> Option<f64> {
        self.ring.get(i).map(|(_, b)| b.applied_nm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::esc_device::AL_ERROR_FLAG;
    use ethercat_wire::cia402::cw;
    use ethercat_wire::objects::{Inputs, Outputs};

    const STATION: u16 = 0x1000;
    const MS: u64 = 1_000_000;

    /// A one-datagram frame as ethercrab sends it; `addr` is ADP | ADO << 16 (or the logical address).
    fn frame(cmd: u8, addr: u32, data: &[u8]) -> Vec<u8> {
        let mut f = vec![0xff; 6];
        f.extend_from_slice(&[0x10; 6]);
        f.extend_from_slice(&[0x88, 0xA4]);
        f.extend_from_slice(&((12 + data.len() as u16) | 0x1000).to_le_bytes());
        f.extend_from_slice(&[cmd, 0x42]);
        f.extend_from_slice(&addr.to_le_bytes());
        f.extend_from_slice(&(data.len() as u16).to_le_bytes());
        f.extend_from_slice(&[0, 0]);
        f.extend_from_slice(data);
        f.extend_from_slice(&[0, 0]);
        f
    }

    /// Send one datagram; (data, wkc) of the reply.
    fn send(d: &mut SoftDevice, cmd: u8, addr: u32, data: &[u8], now: u64) -> (Vec<u8>, u16) {
        let mut f = frame(cmd, addr, data);
        assert!(d.answer(&mut f, now), "answered");
        let n = data.len();
        (f[26..26 + n].to_vec(), u16::from_le_bytes([f[26 + n], f[27 + n]]))
    }

    fn fpwr(d: &mut SoftDevice, ado: u16, data: &[u8], now: u64) {
        send(d, 0x05, u32::from(STATION) | u32::from(ado) << 16, data, now);
    }

    fn sm(start: u16, len: u16, control: u8) -> [u8; 8] {
        let mut b = [0u8; 8];
        b[0..2].copy_from_slice(&start.to_le_bytes());
        b[2..4].copy_from_slice(&len.to_le_bytes());
        b[4] = control;
        b[6] = 1;
        b
    }

    fn fmmu(logical: u32, len: u16, phys: u16, kind: u8) -> [u8; 16] {
        let mut b = [0u8; 16];
        b[0..4].copy_from_slice(&logical.to_le_bytes());
        b[4..6].copy_from_slice(&len.to_le_bytes());
        b[7] = 7;
        b[8..10].copy_from_slice(&phys.to_le_bytes());
        b[11] = kind;
        b[12] = 1;
        b
    }

    /// Expedited SDO download through the mailbox sync managers.
    fn sdo_write(d: &mut SoftDevice, idx: u16, sub: u8, v: &[u8]) -> [u8; 16] {
        let mut req = [0u8; 128];
        req[..8].copy_from_slice(&[0x0a, 0, 0, 0, 0, 0x13, 0x00, 0x20]);
        req[8] = 0x23 | ((4 - v.len() as u8) << 2);
        req[9..11].copy_from_slice(&idx.to_le_bytes());
        req[11] = sub;
        req[12..12 + v.len()].copy_from_slice(v);
        fpwr(d, 0x1000, &req, 0);
        let (resp, _) = send(d, 0x04, u32::from(STATION) | 0x1080 << 16, &[0; 128], 0);
        resp[..16].try_into().unwrap()
    }

    fn image() -> ProcessImage {
        ProcessImage::cst(index::RX_PDO, index::TX_PDO, Entry::new(index::ADDITIONAL_POSITION, 1, 32))
    }

    /// A device brought to Safe-Op (and Op with `dc`) the way a master does, with CST selected.
    fn device(dc: bool) -> SoftDevice {
        let mut d = SoftDevice::new(&Config::default());
        send(&mut d, 0x02, 0x0010 << 16, &STATION.to_le_bytes(), 0);
        fpwr(&mut d, 0x0800, &sm(0x1000, 128, 0x26), 0);
        fpwr(&mut d, 0x0808, &sm(0x1080, 128, 0x22), 0);
        fpwr(&mut d, 0x0120, &[AlState::PreOp.bits(), 0], 0);
        assert_eq!(d.al_state(), Some(AlState::PreOp));
        assert_eq!(sdo_write(&mut d, index::MODES_OF_OPERATION, 0, &[10])[8], 0x60);
        fpwr(&mut d, 0x0810, &sm(0x1100, 4, 0x64), 0);
        fpwr(&mut d, 0x0818, &sm(0x1180, 18, 0x20), 0);
        fpwr(&mut d, 0x0600, &fmmu(0, 18, 0x1180, 1), 0);
        fpwr(&mut d, 0x0610, &fmmu(18, 4, 0x1100, 2), 0);
        fpwr(&mut d, 0x0120, &[AlState::SafeOp.bits(), 0], 0);
        assert_eq!((d.al_state(), d.al_status_code()), (Some(AlState::SafeOp), 0));
        if dc {
            fpwr(&mut d, 0x09A0, &500_000u64.to_le_bytes(), 0);
            fpwr(&mut d, 0x0981, &[0x03], 0);
            fpwr(&mut d, 0x0120, &[AlState::Op.bits(), 0], 0);
            assert_eq!((d.al_state(), d.al_status_code()), (Some(AlState::Op), 0));
        }
        d
    }

    /// One LRW exchange at `now`: (inputs, wkc).
    fn lrw(d: &mut SoftDevice, o: Outputs, now: u64) -> (Inputs, u16) {
        let img = image();
        let mut data = [0u8; 22];
        img.pack_outputs(&o, &mut data[18..]);
        let (back, wkc) = send(d, 0x0C, 0, &data, now);
        (img.unpack_inputs(&back[..18]), wkc)
    }

    fn run(d: &mut SoftDevice, controlword: u16, target_torque: i16, now: u64) -> Inputs {
        lrw(d, Outputs { controlword, target_torque }, now).0
    }

    fn enable(d: &mut SoftDevice, now: u64) {
        for c in [cw::SHUTDOWN, cw::SWITCH_ON, cw::ENABLE_OPERATION] {
            run(d, c, 0, now);
        }
        assert_eq!(d.cia402_state(), State::OperationEnabled);
    }

    #[test]
    fn foreign_and_own_frames_get_no_reply() {
        let mut d = SoftDevice::new(&Config::default());
        assert!(!d.answer(&mut [0u8; 10], 0));
        let mut f = frame(0x07, 0, &[0]);
        f[12] = 0x08;
        f[13] = 0x00;
        assert!(!d.answer(&mut f, 0), "not EtherCAT");
        let mut f = frame(0x07, 0, &[0]);
        assert!(d.answer(&mut f, 0));
        assert_eq!((f[6], u16::from_le_bytes([f[27], f[28]])), (0x12, 1), "marked, counted");
        assert!(!d.answer(&mut f, 0), "an already processed frame");
        assert_eq!(d.al_state(), Some(AlState::Init));
    }

    #[test]
    fn the_inputs_of_an_exchange_are_the_ones_measured_after_the_previous_one() {
        let mut d = device(true);
        enable(&mut d, 0);
        let n = d.exchanges();
        let (first, wkc) = lrw(&mut d, Outputs { controlword: cw::ENABLE_OPERATION, target_torque: 500 }, 0);
        assert_eq!(wkc, 3);
        assert_eq!(first.torque, 0, "read before the torque was applied");
        assert!((d.applied_torque_nm() - 0.015).abs() < 1e-12, "500 per mille of 0.03 N m");
        let second = run(&mut d, cw::ENABLE_OPERATION, 500, 0);
        assert_eq!(second.torque, 500);
        assert_eq!(d.exchanges(), n + 2, "one plant period per exchange");
        let truth = d.plant().true_state();
        assert!(truth.q1_rad > 0.0);
        // The mode display and the statusword follow.
        assert_eq!(State::from_statusword(second.statusword), State::OperationEnabled);
        assert_eq!(d.objects().mode, 10);
    }

    #[test]
    fn op_needs_sync0_at_the_cycle_time() {
        let mut d = device(false);
        fpwr(&mut d, 0x0120, &[AlState::Op.bits(), 0], 0);
        assert_eq!(d.al_status(), 0x14, "Safe-Op with the error indicator");
        assert_eq!(d.al_status_code(), AlStatusCode::InvalidDcSyncConfig.code());
    }

    #[test]
    fn safe_op_reports_the_resting_plant_and_ignores_the_outputs() {
        let mut d = device(false);
        let (i, _) = lrw(&mut d, Outputs { controlword: cw::SHUTDOWN, target_torque: 800 }, 0);
        assert_eq!(i.error_code, 0);
        for _ in 0..5 {
            run(&mut d, cw::ENABLE_OPERATION, 800, 0);
        }
        let i = run(&mut d, cw::ENABLE_OPERATION, 800, 0);
        assert_eq!(State::from_statusword(i.statusword), State::SwitchOnDisabled);
        assert_eq!((i.torque, d.applied_torque_nm()), (0, 0.0));
    }

    #[test]
    fn the_sync_manager_watchdog_trips_and_needs_an_acknowledge_and_a_fault_reset() {
        let mut d = device(true);
        enable(&mut d, 0);
        run(&mut d, cw::ENABLE_OPERATION, 100, 50 * MS);
        run(&mut d, cw::ENABLE_OPERATION, 100, 149 * MS);
        assert_eq!(d.al_state(), Some(AlState::Op), "99 ms since the last outputs");
        let i = run(&mut d, cw::ENABLE_OPERATION, 100, 250 * MS);
        assert_eq!(d.al_status(), 0x14, "Safe-Op with the error indicator");
        assert_eq!(d.al_status_code(), AlStatusCode::SmWatchdog.code());
        assert_eq!(State::from_statusword(i.statusword), State::FaultReactionActive);
        let i = run(&mut d, cw::ENABLE_OPERATION, 100, 251 * MS);
        assert_eq!((State::from_statusword(i.statusword), i.error_code), (State::Fault, ERROR_WATCHDOG));
        assert_eq!(d.applied_torque_nm(), 0.0);
        // Not back up without the acknowledge; then Op, and the fault reset edge.
        fpwr(&mut d, 0x0120, &[AlState::Op.bits(), 0], 252 * MS);
        assert_eq!(d.al_state(), Some(AlState::SafeOp));
        fpwr(&mut d, 0x0120, &[AlState::SafeOp.bits() | AL_ERROR_FLAG, 0], 252 * MS);
        fpwr(&mut d, 0x0120, &[AlState::Op.bits(), 0], 252 * MS);
        assert_eq!(d.al_status(), 0x08);
        run(&mut d, 0, 0, 253 * MS);
        let i = run(&mut d, cw::FAULT_RESET, 0, 253 * MS);
        assert_eq!(State::from_statusword(i.statusword), State::Fault, "reported before this exchange");
        let i = run(&mut d, cw::FAULT_RESET, 0, 253 * MS);
        assert_eq!((State::from_statusword(i.statusword), i.error_code), (State::SwitchOnDisabled, 0));
    }

    #[test]
    fn injected_drive_faults_latch_until_cleared_and_reset() {
        let mut d = device(true);
        enable(&mut d, 0);
        d.faults_mut().drive_fault = Some(0x7500);
        run(&mut d, cw::ENABLE_OPERATION, 200, 0);
        let i = run(&mut d, cw::ENABLE_OPERATION, 200, 0);
        assert_eq!(i.error_code, 0x7500);
        assert_eq!(d.cia402_state(), State::Fault);
        assert_eq!(d.applied_torque_nm(), 0.0);
        run(&mut d, 0, 0, 0);
        run(&mut d, cw::FAULT_RESET, 0, 0);
        assert_eq!(d.cia402_state(), State::Fault, "fault still present");
        d.faults_mut().drive_fault = None;
        run(&mut d, cw::FAULT_RESET, 0, 0);
        assert_eq!(d.cia402_state(), State::Fault, "no rising edge");
        run(&mut d, 0, 0, 0);
        run(&mut d, cw::FAULT_RESET, 0, 0);
        assert_eq!(d.cia402_state(), State::SwitchOnDisabled);
        assert_eq!(d.objects().error_code, 0);
    }

    #[test]
    fn frames_are_dropped_and_working_counters_corrupted_on_request() {
        let mut d = device(true);
        d.faults_mut().drop_next = 2;
        let mut f = frame(0x0C, 0, &[0; 22]);
        assert!(!d.answer(&mut f, 0));
        assert!(!d.answer(&mut f, 0));
        assert!(d.answer(&mut f, 0));
        let exchanges = d.exchanges();
        d.faults_mut().drop_every = 3;
        let answered: Vec<bool> = (0..6).map(|_| d.answer(&mut frame(0x0C, 0, &[0; 22]), 0)).collect();
        assert_eq!(answered.iter().filter(|a| !**a).count(), 2);
        assert_eq!(d.exchanges(), exchanges + 4, "a dropped frame never reaches the device");
        d.faults_mut().drop_every = 0;
        d.faults_mut().wkc_error_next = 1;
        assert_eq!(lrw(&mut d, Outputs::default(), 0).1, 2);
        assert_eq!(lrw(&mut d, Outputs::default(), 0).1, 3);
        d.faults_mut().wkc_error_every = 2;
        let wkcs: Vec<u16> = (0..4).map(|_| lrw(&mut d, Outputs::default(), 0).1).collect();
        assert_eq!(wkcs.iter().filter(|w| **w == 2).count(), 2);
        // Other datagrams keep their working counter.
        d.faults_mut().wkc_error_next = 1;
        assert_eq!(send(&mut d, 0x04, u32::from(STATION) | 0x0130 << 16, &[0, 0], 0).1, 1);
    }

    proptest::proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..200), now in proptest::prelude::any::<u64>()) {
            let mut d = SoftDevice::new(&Config::default());
            let mut f = bytes;
            let _ = d.answer(&mut f, now);
        }

        #[test]
        fn random_datagrams_never_panic(body in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..300), now in proptest::prelude::any::<u64>()) {
            let mut d = device(true);
            let mut f = vec![0xff; 6];
            f.extend_from_slice(&[0x10; 6]);
            f.extend_from_slice(&[0x88, 0xA4]);
            f.extend_from_slice(&((body.len() as u16 & 0x07FF) | 0x1000).to_le_bytes());
            f.extend_from_slice(&body);
            let _ = d.answer(&mut f, now);
            let _ = d.answer(&mut frame(0x0C, 0, &[0xA5; 22]), now);
        }
    }
}
