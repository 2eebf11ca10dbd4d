//! The real ethercrab 0.7.1 master against the software EtherCAT device,
//! in-process: a thread shuttles ethercrab's frames (PduTx → `SoftDevice::answer`
//! → PduRx). The device-local time is virtual: 10 us per frame, plus what a
//! test adds to jump ahead, so nothing depends on wall-clock timing.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::{Wake, Waker};
use std::thread::{self, JoinHandle};
use std::time::Duration;

use ethercat_device::esc_device::{AlState, AlStatusCode, AL_ERROR_FLAG};
use ethercat_device::soft_drive::{SoftDevice, ERROR_WATCHDOG, WATCHDOG_NS};
use ethercat_wire::cia402::{cw, State};
use ethercat_wire::objects::{index, Entry, Inputs, Outputs, ProcessImage};
use ethercrab::error::Error;
use ethercrab::subdevice_group::{DcConfiguration, HasDc, Op};
use ethercrab::{
    DcSync, DefaultLock, MainDevice, MainDeviceConfig, PduRx, PduStorage, PduTx, SubDeviceGroup, Timeouts,
};
use futures_lite::future::block_on;
use sea_core::Config;

const MAX_FRAMES: usize = 16;
const MAX_PDU_DATA: usize = PduStorage::element_size(1100);
const PDI_LEN: usize = 64;
/// Virtual device time per frame, ns.
const FRAME_NS: u64 = 10_000;

type Group = SubDeviceGroup<2, PDI_LEN, DefaultLock, Op, HasDc>;

struct Unpark(thread::Thread);

impl Wake for Unpark {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
}

/// The device, its clock and the frame shuttle.
struct Bench {
    device: Arc<Mutex<SoftDevice>>,
    clock: &'static AtomicU64,
    stop: Arc<AtomicBool>,
    shuttle: Option<JoinHandle<()>>,
    image: ProcessImage,
}

impl Bench {
    fn device(&self) -> MutexGuard<'_, SoftDevice> {
        self.device.lock().expect("device lock")
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.shuttle.take() {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

fn shuttle(
    mut tx: PduTx<'static>,
    mut rx: PduRx<'static>,
    device: Arc<Mutex<SoftDevice>>,
    clock: &'static AtomicU64,
    stop: Arc<AtomicBool>,
) -> JoinHandle<()> {
    thread::spawn(move || {
        let waker = Waker::from(Arc::new(Unpark(thread::current())));
        let mut buf: Vec<u8> = Vec::with_capacity(1536);
        while !stop.load(Ordering::SeqCst) {
            tx.replace_waker(&waker);
            let mut any = false;
            while let Some(frame) = tx.next_sendable_frame() {
                any = true;
                buf.clear();
                let sent = frame.send_blocking(|bytes| {
                    buf.extend_from_slice(bytes);
                    Ok(bytes.len())
                });
                if sent.is_err() {
                    continue;
                }
                let now = clock.fetch_add(FRAME_NS, Ordering::SeqCst) + FRAME_NS;
                let answered = device.lock().expect("device lock").answer(&mut buf, now);
                if answered {
                    rx.receive_frame(&buf).expect("receive_frame");
                }
            }
            if !any {
                thread::park_timeout(Duration::from_millis(1));
            }
        }
    })
}

/// A MainDevice wired to a fresh SoftDevice.
fn bench() -> (MainDevice<'static>, Bench) {
    bench_of(SoftDevice::new(&Config::default()))
}

/// A MainDevice wired to `device` (of default configs).
fn bench_of(device: SoftDevice) -> (MainDevice<'static>, Bench) {
    let storage: &'static PduStorage<MAX_FRAMES, MAX_PDU_DATA> = Box::leak(Box::new(PduStorage::new()));
    let (tx, rx, pdu_loop) = storage.try_split().expect("split once");
    let clock: &'static AtomicU64 = Box::leak(Box::new(AtomicU64::new(1_000_000_000)));
    let config = Config::default();
    let device = Arc::new(Mutex::new(device));
    let stop = Arc::new(AtomicBool::new(false));
    let handle = shuttle(tx, rx, device.clone(), clock, stop.clone());
    // ethercrab's timers are wall-clock (only the device time is virtual):
    // the bring-up timeouts of the config, which ride out a stall of this
    // test's threads on a loaded machine (ethercrab's own EEPROM default,
    // 10 ms, does not).
    let e = &config.drive.ethercat;
    let ms = |v: u32| Duration::from_millis(u64::from(v));
    let timeouts = Timeouts {
        pdu: ms(e.bring_up_pdu_timeout_ms),
        eeprom: ms(e.bring_up_eeprom_timeout_ms),
        mailbox_echo: ms(e.bring_up_mailbox_timeout_ms),
        mailbox_response: ms(e.bring_up_mailbox_timeout_ms),
        state_transition: Duration::from_secs_f64(e.bring_up_timeout_s),
        ..Timeouts::default()
    };
    let md = MainDevice::new(
        pdu_loop,
        timeouts,
        MainDeviceConfig { dc_static_sync_iterations: 10, ..MainDeviceConfig::default() },
    );
    let link = Entry::new(e.link_encoder_index, e.link_encoder_subindex, 32);
    let image = ProcessImage::cst(e.rx_pdo_index, e.tx_pdo_index, link);
    (md, Bench { device, clock, stop, shuttle: Some(handle), image })
}

/// Init → Pre-Op (PDO mapping and CST over SDO) → DC SYNC0 at 500 us → Op.
async fn bring_up(md: &MainDevice<'static>, bench: &Bench) -> Result<Group, Error> {
    let clock = bench.clock;
    let mut group = md.init_single_group::<2, PDI_LEN>(move || clock.load(Ordering::SeqCst)).await?;
    assert_eq!(group.len(), 1);
    assert_eq!(bench.device().al_state(), Some(AlState::PreOp));
    let img = &bench.image;
    {
        let sd = group.subdevice(md, 0)?;
        assert_eq!(sd.name(), "sea software CiA 402 drive");
        let rx: Vec<u32> = img.rx.iter().map(|e| e.mapping()).collect();
        let tx: Vec<u32> = img.tx.iter().map(|e| e.mapping()).collect();
        sd.sdo_write(index::SM2_ASSIGN, 0, 0u8).await?;
        sd.sdo_write_array(img.rx_pdo, &rx).await?;
        sd.sdo_write(index::SM2_ASSIGN, 1, img.rx_pdo).await?;
        sd.sdo_write(index::SM2_ASSIGN, 0, 1u8).await?;
        sd.sdo_write(index::SM3_ASSIGN, 0, 0u8).await?;
        sd.sdo_write_array(img.tx_pdo, &tx).await?;
        sd.sdo_write(index::SM3_ASSIGN, 1, img.tx_pdo).await?;
        sd.sdo_write(index::SM3_ASSIGN, 0, 1u8).await?;
        sd.sdo_write(index::MODES_OF_OPERATION, 0, 10i8).await?;
        assert_eq!(sd.sdo_read::<i8>(index::MODES_DISPLAY, 0).await?, 10);
        assert_eq!(sd.sdo_read::<u32>(index::RATED_TORQUE, 0).await?, 30);
        // A mode other than CST is refused with "value range exceeded".
        let refused = sd.sdo_write(index::MODES_OF_OPERATION, 0, 8i8).await;
        assert!(
            matches!(refused, Err(Error::Mailbox(ethercrab::error::MailboxError::Aborted { code, .. })) if u32::from(code) == 0x0609_0030),
            "{refused:?}"
        );
    }
    for mut sd in group.iter_mut(md) {
        sd.set_dc_sync(DcSync::Sync0);
    }
    let group = group.into_pre_op_pdi(md).await?;
    let group = group
        .configure_dc_sync(
            md,
            DcConfiguration {
                start_delay: Duration::from_millis(10),
                sync0_period: Duration::from_micros(500),
                sync0_shift: Duration::ZERO,
            },
        )
        .await?;
    let group = group.into_op(md).await?;
    assert_eq!(bench.device().al_state(), Some(AlState::Op));
    Ok(group)
}

/// One cycle: outputs out, inputs back.
async fn cycle(
    md: &MainDevice<'static>,
    group: &Group,
    img: &ProcessImage,
    o: Outputs,
) -> Result<(Inputs, u16), Error> {
    {
        let sd = group.subdevice(md, 0)?;
        img.pack_outputs(&o, &mut sd.outputs_raw_mut());
    }
    let r = group.tx_rx(md).await?;
    let sd = group.subdevice(md, 0)?;
    let inputs = img.unpack_inputs(&sd.inputs_raw());
    Ok((inputs, r.working_counter))
}

/// Send `controlword` until the statusword shows `want` (at most 10 cycles).
async fn reach(md: &MainDevice<'static>, group: &Group, img: &ProcessImage, controlword: u16, want: State) -> Inputs {
    for _ in 0..10 {
        let (i, wkc) = cycle(md, group, img, Outputs { controlword, target_torque: 0 }).await.expect("cycle");
        assert_eq!(wkc, 3);
        if State::from_statusword(i.statusword) == want {
            return i;
        }
    }
    panic!("drive did not reach {want:?} with controlword {controlword:#06x}");
}

async fn enable(md: &MainDevice<'static>, group: &Group, img: &ProcessImage) {
    reach(md, group, img, cw::SHUTDOWN, State::ReadyToSwitchOn).await;
    reach(md, group, img, cw::SWITCH_ON, State::SwitchedOn).await;
    reach(md, group, img, cw::ENABLE_OPERATION, State::OperationEnabled).await;
}

#[test]
fn ethercrab_brings_the_device_to_op_and_torque_moves_the_motor() {
    let (md, bench) = bench();
    block_on(async {
        let group = bring_up(&md, &bench).await.expect("bring-up");
        let img = &bench.image;
        let (first, wkc) = cycle(&md, &group, img, Outputs::default()).await.expect("first cycle");
        assert_eq!(wkc, 3);
        assert_eq!(first.error_code, 0);
        enable(&md, &group, img).await;
        assert_eq!(bench.device().cia402_state(), State::OperationEnabled);

        let start = first.position;
        let mut last = first;
        for _ in 0..200 {
            let o = Outputs { controlword: cw::ENABLE_OPERATION, target_torque: 300 };
            let (i, wkc) = cycle(&md, &group, img, o).await.expect("cycle");
            assert_eq!(wkc, 3, "working counter of one drive with inputs and outputs");
            last = i;
        }
        assert_eq!(last.torque, 300, "torque actual echoes the target");
        assert!(last.position - start > 100, "motor moved forward: {} -> {}", start, last.position);
        assert!(bench.device().plant().true_state().q1_rad > 0.0);
        let exchanges_before = bench.device().exchanges();

        for _ in 0..200 {
            let o = Outputs { controlword: cw::ENABLE_OPERATION, target_torque: -300 };
            last = cycle(&md, &group, img, o).await.expect("cycle").0;
        }
        assert_eq!(last.torque, -300);
        assert!(last.position < start - 100, "motor moved backwards: {}", last.position);
        assert_eq!(bench.device().exchanges(), exchanges_before + 200, "one plant period per exchange");

        // Above 0x6072 (1000 per mille) the torque is clamped.
        for _ in 0..3 {
            let o = Outputs { controlword: cw::ENABLE_OPERATION, target_torque: 5000 };
            last = cycle(&md, &group, img, o).await.expect("cycle").0;
        }
        assert_eq!(last.torque, 1000);
    });
}

#[test]
fn frame_drops_wkc_errors_and_drive_faults_reach_the_master() {
    let (md, bench) = bench();
    block_on(async {
        let group = bring_up(&md, &bench).await.expect("bring-up");
        let img = &bench.image;
        enable(&md, &group, img).await;
        let run = Outputs { controlword: cw::ENABLE_OPERATION, target_torque: 100 };

        // A dropped frame: that tx_rx times out, the next one works.
        bench.device().faults_mut().drop_next = 1;
        let dropped = cycle(&md, &group, img, run).await;
        assert!(matches!(dropped, Err(Error::Timeout(ethercrab::error::TimeoutError::Pdu))), "{dropped:?}");
        assert_eq!(cycle(&md, &group, img, run).await.expect("after the drop").1, 3);

        // A working-counter error shows in the response, the exchange still happens.
        bench.device().faults_mut().wkc_error_next = 1;
        assert_eq!(cycle(&md, &group, img, run).await.expect("wkc error").1, 2);
        assert_eq!(cycle(&md, &group, img, run).await.expect("after").1, 3);

        // An injected drive fault: Fault with the error code until cleared and reset.
        bench.device().faults_mut().drive_fault = Some(0x2310);
        let mut i = Inputs::default();
        for _ in 0..3 {
            i = cycle(&md, &group, img, run).await.expect("cycle").0;
        }
        assert_eq!(State::from_statusword(i.statusword), State::Fault);
        assert_eq!(i.error_code, 0x2310);
        assert_eq!(i.torque, 0, "no torque in Fault");
        // A reset edge while the fault is present does nothing.
        for controlword in [cw::FAULT_RESET, 0, cw::FAULT_RESET, 0] {
            i = cycle(&md, &group, img, Outputs { controlword, target_torque: 0 }).await.expect("cycle").0;
        }
        assert_eq!(State::from_statusword(i.statusword), State::Fault);
        bench.device().faults_mut().drive_fault = None;
        // Cleared, but no edge yet (bit 7 held low): still Fault.
        i = cycle(&md, &group, img, Outputs { controlword: 0, target_torque: 0 }).await.expect("cycle").0;
        assert_eq!(State::from_statusword(i.statusword), State::Fault);
        let reset = reach(&md, &group, img, cw::FAULT_RESET, State::SwitchOnDisabled).await;
        assert_eq!(reset.error_code, 0);
        enable(&md, &group, img).await;
    });
}

#[test]
fn missing_outputs_trip_the_sync_manager_watchdog() {
    let (md, bench) = bench();
    block_on(async {
        let group = bring_up(&md, &bench).await.expect("bring-up");
        let img = &bench.image;
        enable(&md, &group, img).await;
        // The master stalls for longer than the watchdog (device time).
        bench.clock.fetch_add(WATCHDOG_NS + 1_000_000, Ordering::SeqCst);
        let run = Outputs { controlword: cw::ENABLE_OPERATION, target_torque: 100 };
        let (i, _) = cycle(&md, &group, img, run).await.expect("cycle");
        let status = bench.device().al_status();
        let code = bench.device().al_status_code();
        assert_eq!(status, u16::from(AlState::SafeOp.bits() | AL_ERROR_FLAG));
        assert_eq!((status, code), (0x14, 0x001B), "the register values");
        assert_eq!(code, AlStatusCode::SmWatchdog.code());
        // The inputs of the tripping exchange already show the drive fault.
        assert!(matches!(State::from_statusword(i.statusword), State::FaultReactionActive | State::Fault));
        let (i, _) = cycle(&md, &group, img, run).await.expect("cycle");
        assert_eq!(State::from_statusword(i.statusword), State::Fault);
        assert_eq!(i.error_code, ERROR_WATCHDOG);
        assert_eq!(bench.device().applied_torque_nm(), 0.0);
    });
}

type Chain = SubDeviceGroup<16, 512, DefaultLock, Op, HasDc>;

/// One cycle of the chain: SubDevice i's outputs `o(i)`; every one's inputs and the working counter.
async fn chain_cycle(
    md: &MainDevice<'static>,
    group: &Chain,
    img: &ProcessImage,
    o: impl Fn(usize) -> Outputs,
) -> (Vec<Inputs>, u16) {
    for i in 0..group.len() {
        let sd = group.subdevice(md, i).expect("subdevice");
        img.pack_outputs(&o(i), &mut sd.outputs_raw_mut());
    }
    let r = group.tx_rx(md).await.expect("tx_rx");
    let inputs =
        (0..group.len()).map(|i| img.unpack_inputs(&group.subdevice(md, i).expect("subdevice").inputs_raw())).collect();
    (inputs, r.working_counter)
}

#[test]
fn ethercrab_brings_a_chain_of_4_or_12_drives_to_op_together_and_each_plant_gets_its_own_torque() {
    for chain in [4, 12] {
        a_chain_of(chain);
    }
}

fn a_chain_of(chain: usize) {
    const CHAIN_MAX: usize = 16;
    assert!(chain <= CHAIN_MAX);
    let (md, bench) = bench_of(SoftDevice::chain(&vec![Config::default(); chain]));
    block_on(async {
        let clock = bench.clock;
        let mut group = md.init_single_group::<16, 512>(move || clock.load(Ordering::SeqCst)).await.expect("init");
        assert_eq!(group.len(), chain, "every SubDevice of the chain found");
        let img = &bench.image;
        let rx: Vec<u32> = img.rx.iter().map(|e| e.mapping()).collect();
        let tx: Vec<u32> = img.tx.iter().map(|e| e.mapping()).collect();
        for (i, sd) in group.iter(&md).enumerate() {
            // Auto-increment addressing gave them their station addresses in chain order.
            assert_eq!(sd.configured_address(), 0x1000 + i as u16);
            sd.sdo_write(index::SM2_ASSIGN, 0, 0u8).await.expect("sdo");
            sd.sdo_write_array(img.rx_pdo, &rx).await.expect("sdo");
            sd.sdo_write(index::SM2_ASSIGN, 1, img.rx_pdo).await.expect("sdo");
            sd.sdo_write(index::SM2_ASSIGN, 0, 1u8).await.expect("sdo");
            sd.sdo_write(index::SM3_ASSIGN, 0, 0u8).await.expect("sdo");
            sd.sdo_write_array(img.tx_pdo, &tx).await.expect("sdo");
            sd.sdo_write(index::SM3_ASSIGN, 1, img.tx_pdo).await.expect("sdo");
            sd.sdo_write(index::SM3_ASSIGN, 0, 1u8).await.expect("sdo");
            sd.sdo_write(index::MODES_OF_OPERATION, 0, 10i8).await.expect("sdo");
        }
        for mut sd in group.iter_mut(&md) {
            sd.set_dc_sync(DcSync::Sync0);
        }
        let group = group.into_pre_op_pdi(&md).await.expect("pre-op pdi");
        let dc = DcConfiguration {
            start_delay: Duration::from_millis(10),
            sync0_period: Duration::from_micros(500),
            sync0_shift: Duration::ZERO,
        };
        let group: Chain = group.configure_dc_sync(&md, dc).await.expect("dc").into_op(&md).await.expect("op");
        for i in 0..chain {
            assert_eq!(bench.device().al_state_at(i), Some(AlState::Op), "SubDevice {i}");
        }
        // Every drive's CiA 402 state machine stepped in the same cycles.
        let steps = [
            (cw::SHUTDOWN, State::ReadyToSwitchOn),
            (cw::SWITCH_ON, State::SwitchedOn),
            (cw::ENABLE_OPERATION, State::OperationEnabled),
        ];
        let mut cycles = 0;
        for (controlword, want) in steps {
            for _ in 0..10 {
                let (inputs, wkc) = chain_cycle(&md, &group, img, |_| Outputs { controlword, target_torque: 0 }).await;
                cycles += 1;
                assert_eq!(wkc, 3 * chain as u16, "every SubDevice read and wrote");
                if inputs.iter().all(|i| State::from_statusword(i.statusword) == want) {
                    break;
                }
            }
            for i in 0..chain {
                assert_eq!(bench.device().cia402_state_at(i), Some(want), "SubDevice {i}");
            }
        }
        assert!(cycles <= 6, "all {chain} enabled together in {cycles} cycles");
        // Each drive its own torque, each plant its own motion.
        let torque = |i: usize| 50 * (i as i16 + 1);
        let mut last = Vec::new();
        for _ in 0..200 {
            let o = |i| Outputs { controlword: cw::ENABLE_OPERATION, target_torque: torque(i) };
            last = chain_cycle(&md, &group, img, o).await.0;
        }
        let d = bench.device();
        let applied: Vec<f64> = (0..chain).map(|i| d.applied_torque_nm_at(i).unwrap()).collect();
        assert_eq!(last.len(), chain);
        for (i, inputs) in last.iter().enumerate() {
            assert_eq!(inputs.torque, torque(i), "SubDevice {i} echoes its own target");
        }
        assert!(applied.windows(2).all(|w| w[1] > w[0] && w[0] > 0.0), "{applied:?}");
        let moved: Vec<f64> = (0..chain).map(|i| d.plant_at(i).unwrap().true_state().q1_rad).collect();
        assert!(moved.windows(2).all(|w| w[1] > w[0]), "more torque, further: {moved:?}");
    });
}
