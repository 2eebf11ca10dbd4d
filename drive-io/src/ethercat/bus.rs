//! The EtherCAT master of drive-io: ethercrab bringing the CiA 402 drives
//! of one segment (one per axis, in the order of the line) up to OP in one
//! group (identity, PDO mapping, CST mode checked in 0x6061, drive limits,
//! rated torque, distributed clocks with SYNC0 at the cycle period) and
//! exchanging the process data of all of them in one frame per cycle.
//!
//! ethercrab's futures are driven on the calling thread ([`drive`]): poll,
//! send whatever frames became ready, read what came back, poll again, until
//! the future is done or a deadline passes (then it is dropped, which
//! releases its frame). No tx/rx task, no executor and no cross-thread
//! wake-up inside the cycle: on this VM each wake-up costs ~50 µs.

use std::future::Future;
use std::pin::pin;
use std::task::{Context, Poll, Waker};
use std::time::Duration;

use ethercrab::subdevice_group::{DcConfiguration, HasDc, NoDc, Op};
use ethercrab::{
    DcSync, DefaultLock, MainDevice, MainDeviceConfig, PduRx, PduStorage, PduTx, RetryBehaviour, SubDeviceGroup,
    Timeouts,
};
use sea_core::config::{whole_ns, EthercatConfig};
use sea_ipc::clock::{now_ns, sleep_until};
use thiserror::Error;

use ethercat_wire::cia402::MODE_CST;
use ethercat_wire::link::{LinkError, Transport};
use ethercat_wire::objects::{index, Entry, Inputs, Outputs, ProcessImage};

/// Frames in flight at most.
const MAX_FRAMES: usize = 16;
/// PDU storage of one master.
pub type Storage = PduStorage<MAX_FRAMES, { PduStorage::element_size(1100) }>;
/// SubDevices a bus may hold: a robot's axes (ethercrab needs a power of two > 1).
const MAX_SUBDEVICES: usize = sea_core::config::AXES_MAX;
/// Process-image bytes of the group (16 drives of the CST image with room to spare).
const MAX_PDI: usize = 512;
/// Expected working counter of the cyclic LRW per drive: its inputs read (+1) and outputs written (+2).
pub const EXPECTED_WKC: u16 = 3;
/// How often the exchange loop looks again for a reply, ns.
const POLL_STEP_NS: u64 = 10_000;
/// How long the exchange loop spins before sleeping in steps, ns.
const SPIN_NS: u64 = 30_000;

type OpGroup<DC> = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, Op, DC>;

/// The group in OP, with or without distributed clocks.
enum Group {
    Dc(OpGroup<HasDc>),
    Free(OpGroup<NoDc>),
}

/// Why bring-up failed.
#[derive(Debug, Error)]
pub enum BringUpError {
    /// An ethercrab call failed.
    #[error("{step}: {error}")]
    Bus {
        /// The bring-up step.
        step: &'static str,
        /// ethercrab's error.
        error: ethercrab::error::Error,
    },
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A step did not finish in time.
    #[error("{step} did not finish within {timeout_ms} ms")]
    Timeout {
        /// The step.
        step: &'static str,
        /// Its time limit, ms.
        timeout_ms: u64,
    },
    /// The PDU storage could not be split (it is in use).
    #[error("the ethercrab PDU storage is already in use")]
    Storage,
    /// Not as many SubDevices on the segment as drives configured.
    #[error("found {found} EtherCAT SubDevices, expected {expected} (one drive per axis)")]
    Count {
        /// SubDevices found.
        found: usize,
        /// Drives configured.
        expected: usize,
    },
    /// The drive's identity is not the configured one.
    #[error(
        "drive identity vendor {vendor:#010x} product {product:#010x}, drive.ethercat expects {want_vendor:#010x} / {want_product:#010x}"
    )]
    Identity {
        /// Vendor id found.
        vendor: u32,
        /// Product code found.
        product: u32,
        /// Vendor id configured.
        want_vendor: u32,
        /// Product code configured.
        want_product: u32,
    },
    /// The drive did not take cyclic synchronous torque mode.
    #[error("the drive reports mode {0} in 0x6061 after 0x6060 = 10 (cyclic synchronous torque)")]
    Mode(i8),
    /// The drive's rated torque differs from the configured scaling.
    #[error(
        "the drive's rated torque (0x6076) is {drive_mnm} mN m, drive.ethercat.rated_torque_nm is {config_nm} N m"
    )]
    RatedTorque {
        /// 0x6076, mN m.
        drive_mnm: u32,
        /// Configured, N m.
        config_nm: f64,
    },
}

/// Why a cycle's exchange brought no valid inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ExchangeFault {
    /// No reply within the exchange timeout (frame lost, device gone, link down).
    #[error("no reply within the exchange timeout")]
    Lost,
    /// The working counter was wrong (the drive did not read or write its process data).
    #[error("working counter {got}, expected {want}")]
    WorkingCounter {
        /// Received.
        got: u16,
        /// Expected.
        want: u16,
    },
    /// The drive left OP.
    #[error("the drive left OP")]
    NotOp,
    /// Sending failed or ethercrab refused the frame.
    #[error("the frame could not be sent or was refused")]
    Bus,
}

/// Drive `fut` on this thread over `link` until it is done or `deadline_ns`
/// (monotonic) passes; `None` on the deadline (the future is dropped).
pub fn drive<F: Future, T: Transport>(
    fut: F,
    tx: &mut PduTx<'_>,
    rx: &mut PduRx<'_>,
    link: &mut T,
    deadline_ns: u64,
) -> Result<Option<F::Output>, LinkError> {
    let mut fut = pin!(fut);
    let mut cx = Context::from_waker(Waker::noop());
    let start = now_ns();
    loop {
        // Replies first: one that came in while this thread was not running
        // (a stall of the host) is handed to ethercrab before its timers are
        // looked at, so the stall alone does not time the frame out.
        let mut received = false;
        while let Some(bytes) = link.recv()? {
            // Late replies to dropped futures and our own frames are refused: harmless.
            let _ = rx.receive_frame(bytes);
            received = true;
        }
        let now = now_ns();
        // Past the deadline is lost even if a reply is at hand (the cyclic
        // exchange's budget is the drive's, not the host's).
        if now >= deadline_ns {
            return Ok(None);
        }
        if let Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
            return Ok(Some(v));
        }
        let mut failed: Option<LinkError> = None;
        while let Some(frame) = tx.next_sendable_frame() {
            let sent = frame.send_blocking(|bytes| match link.send(bytes) {
                Ok(()) => Ok(bytes.len()),
                Err(e) => {
                    failed = Some(e);
                    Err(ethercrab::error::Error::SendFrame)
                }
            });
            if let Some(e) = failed.take() {
                return Err(e);
            }
            // A refused frame is put back by ethercrab and times out in its future.
            let _ = sent;
        }
        if !received {
            if now.saturating_sub(start) < SPIN_NS {
                std::hint::spin_loop();
            } else {
                sleep_until((now + POLL_STEP_NS).min(deadline_ns));
            }
        }
    }
}

/// An ethercrab master with the CiA 402 drives of a segment in OP.
pub struct Bus<T: Transport> {
    md: &'static MainDevice<'static>,
    tx: PduTx<'static>,
    rx: PduRx<'static>,
    link: T,
    group: Group,
    /// Each drive's process image, in the order of the line.
    images: Vec<ProcessImage>,
    exchange_timeout_ns: u64,
}

impl<T: Transport> std::fmt::Debug for Bus<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus").field("images", &self.images).finish()
    }
}

/// The process image `config` asks for.
pub fn image_of(config: &EthercatConfig) -> ProcessImage {
    let link = Entry::new(config.link_encoder_index, config.link_encoder_subindex, 32);
    ProcessImage::cst(config.rx_pdo_index, config.tx_pdo_index, link)
}

/// ethercrab's timeouts for the bring-up `config` asks for: every one a
/// host stall of tens of ms can hit (PDU, EEPROM, mailbox, AL state
/// transition) from `drive.ethercat.bring_up_*`. The cyclic exchange is
/// bounded by its own deadline ([`Bus::exchange_all`]), well inside these.
pub fn timeouts_of(config: &EthercatConfig) -> Timeouts {
    let ms = |v: u32| Duration::from_millis(u64::from(v));
    let mailbox = ms(config.bring_up_mailbox_timeout_ms);
    Timeouts {
        state_transition: Duration::from_secs_f64(config.bring_up_timeout_s),
        pdu: ms(config.bring_up_pdu_timeout_ms),
        eeprom: ms(config.bring_up_eeprom_timeout_ms),
        wait_loop_delay: Duration::from_micros(200),
        mailbox_echo: mailbox,
        mailbox_response: mailbox,
    }
}

fn bus(step: &'static str) -> impl Fn(ethercrab::error::Error) -> BringUpError {
    move |error| BringUpError::Bus { step, error }
}

impl<T: Transport> Bus<T> {
    /// Bring the drive on `link` up to OP with zero outputs (the CiA 402
    /// state machine is stepped cyclically afterwards). The PDU storage and
    /// the ethercrab MainDevice live for the rest of the process.
    pub fn bring_up(config: &EthercatConfig, period_s: f64, link: T) -> Result<Self, BringUpError> {
        Self::bring_up_line(std::slice::from_ref(config), period_s, link)
    }

    /// Bring the drives on `link` up to OP in one group, drive i with
    /// `configs[i]` (the order of the line; the first config's timeouts and
    /// distributed-clocks choice are the bus's).
    pub fn bring_up_line(configs: &[EthercatConfig], period_s: f64, mut link: T) -> Result<Self, BringUpError> {
        let config = configs.first().ok_or(BringUpError::Count { found: 0, expected: 0 })?;
        let storage: &'static Storage = Box::leak(Box::new(Storage::new()));
        let (mut tx, mut rx, pdu_loop) = storage.try_split().map_err(|()| BringUpError::Storage)?;
        let step_timeout = Duration::from_secs_f64(config.bring_up_timeout_s);
        let timeouts = timeouts_of(config);
        let md_config = MainDeviceConfig { dc_static_sync_iterations: 100, retry_behaviour: RetryBehaviour::Count(3) };
        let md: &'static MainDevice<'static> = Box::leak(Box::new(MainDevice::new(pdu_loop, timeouts, md_config)));
        let images: Vec<ProcessImage> = configs.iter().map(image_of).collect();
        let period = Duration::from_secs_f64(period_s);
        // Init, mapping and the AL transitions each wait at most their own timeouts.
        let whole = (step_timeout.as_nanos() as u64).saturating_mul(8);
        let group = drive(configure(md, configs, &images, period), &mut tx, &mut rx, &mut link, now_ns() + whole)?
            .ok_or(BringUpError::Timeout { step: "bring-up to SAFE-OP", timeout_ms: whole / 1_000_000 })??;
        let mut bus = Self {
            md,
            tx,
            rx,
            link,
            group,
            images,
            exchange_timeout_ns: whole_ns(config.exchange_timeout_fraction * period_s),
        };
        let zeros = vec![Outputs::default(); configs.len()];
        let mut inputs = vec![Inputs::default(); configs.len()];
        // OP is reached while process data flows (as a real drive's SM watchdog wants).
        let period_ns = whole_ns(period_s);
        let until = now_ns() + step_timeout.as_nanos() as u64;
        let mut due = now_ns();
        loop {
            due += period_ns;
            sleep_until(due);
            match bus.exchange_all(&zeros, &mut inputs) {
                Ok(()) => return Ok(bus),
                Err(_) if now_ns() < until => {}
                Err(_) => {
                    return Err(BringUpError::Timeout {
                        step: "SAFE-OP -> OP",
                        timeout_ms: step_timeout.as_millis() as u64,
                    })
                }
            }
        }
    }

    /// How long an exchange may take from now on, ns (lockstep runs wait
    /// longer than a realtime cycle can).
    pub fn set_exchange_timeout_ns(&mut self, ns: u64) {
        self.exchange_timeout_ns = ns;
    }

    /// The process image of the first drive.
    pub fn image(&self) -> &ProcessImage {
        &self.images[0]
    }

    /// Drives on the bus.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// Whether there are none (never: bring-up needs one).
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// One cycle of a one-drive bus: send `outputs`, bring back the inputs latched by the drive.
    pub fn exchange(&mut self, outputs: &Outputs) -> Result<Inputs, ExchangeFault> {
        let mut inputs = [Inputs::default()];
        self.exchange_all(std::slice::from_ref(outputs), &mut inputs)?;
        Ok(inputs[0])
    }

    /// One cycle of every drive in one frame: drive i gets `outputs[i]`,
    /// its latched inputs go into `inputs[i]` (left as they were on a fault).
    pub fn exchange_all(&mut self, outputs: &[Outputs], inputs: &mut [Inputs]) -> Result<(), ExchangeFault> {
        let Self { md, tx, rx, link, group, images, exchange_timeout_ns } = self;
        let md: &'static MainDevice<'static> = md;
        let deadline = now_ns() + *exchange_timeout_ns;
        let expected = EXPECTED_WKC * images.len() as u16;
        let result = match group {
            Group::Dc(g) => {
                for (i, (image, o)) in images.iter().zip(outputs).enumerate() {
                    let sd = g.subdevice(md, i).map_err(|_| ExchangeFault::Bus)?;
                    image.pack_outputs(o, &mut sd.outputs_raw_mut());
                }
                drive(async { g.tx_rx_dc(md).await.map(|r| (r.working_counter, r.all_op())) }, tx, rx, link, deadline)
            }
            Group::Free(g) => {
                for (i, (image, o)) in images.iter().zip(outputs).enumerate() {
                    let sd = g.subdevice(md, i).map_err(|_| ExchangeFault::Bus)?;
                    image.pack_outputs(o, &mut sd.outputs_raw_mut());
                }
                drive(async { g.tx_rx(md).await.map(|r| (r.working_counter, r.all_op())) }, tx, rx, link, deadline)
            }
        };
        let (wkc, all_op) = match result {
            Ok(Some(Ok(r))) => r,
            Ok(None) => return Err(ExchangeFault::Lost),
            Ok(Some(Err(ethercrab::error::Error::Timeout(_)))) => return Err(ExchangeFault::Lost),
            Ok(Some(Err(_))) | Err(_) => return Err(ExchangeFault::Bus),
        };
        if wkc != expected {
            return Err(ExchangeFault::WorkingCounter { got: wkc, want: expected });
        }
        if !all_op {
            return Err(ExchangeFault::NotOp);
        }
        for (i, (image, input)) in images.iter().zip(inputs.iter_mut()).enumerate() {
            *input = match group {
                Group::Dc(g) => g.subdevice(md, i).map(|sd| image.unpack_inputs(&sd.inputs_raw())),
                Group::Free(g) => g.subdevice(md, i).map(|sd| image.unpack_inputs(&sd.inputs_raw())),
            }
            .map_err(|_| ExchangeFault::Bus)?;
        }
        Ok(())
    }

    /// The link (e.g. to inject faults into an in-process device).
    pub fn link_mut(&mut self) -> &mut T {
        &mut self.link
    }
}

/// PRE-OP configuration and the way to SAFE-OP, then request OP.
async fn configure(
    md: &'static MainDevice<'static>,
    configs: &[EthercatConfig],
    images: &[ProcessImage],
    period: Duration,
) -> Result<Group, BringUpError> {
    let mut group =
        md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercrab::std::ethercat_now).await.map_err(bus("init"))?;
    if group.len() != configs.len() {
        return Err(BringUpError::Count { found: group.len(), expected: configs.len() });
    }
    let dc = configs[0].distributed_clocks;
    for (mut sd, (config, image)) in group.iter_mut(md).zip(configs.iter().zip(images)) {
        let id = sd.identity();
        let vendor_ok = config.vendor_id == 0 || config.vendor_id == id.vendor_id;
        let product_ok = config.product_code == 0 || config.product_code == id.product_id;
        if !(vendor_ok && product_ok) {
            return Err(BringUpError::Identity {
                vendor: id.vendor_id,
                product: id.product_id,
                want_vendor: config.vendor_id,
                want_product: config.product_code,
            });
        }
        let map = bus("PDO mapping");
        sd.sdo_write(index::SM2_ASSIGN, 0, 0u8).await.map_err(&map)?;
        sd.sdo_write(index::SM3_ASSIGN, 0, 0u8).await.map_err(&map)?;
        for (pdo, entries) in [(image.rx_pdo, &image.rx), (image.tx_pdo, &image.tx)] {
            sd.sdo_write(pdo, 0, 0u8).await.map_err(&map)?;
            for (i, e) in entries.iter().enumerate() {
                sd.sdo_write(pdo, i as u8 + 1, e.mapping()).await.map_err(&map)?;
            }
            sd.sdo_write(pdo, 0, entries.len() as u8).await.map_err(&map)?;
        }
        sd.sdo_write(index::SM2_ASSIGN, 1, image.rx_pdo).await.map_err(&map)?;
        sd.sdo_write(index::SM2_ASSIGN, 0, 1u8).await.map_err(&map)?;
        sd.sdo_write(index::SM3_ASSIGN, 1, image.tx_pdo).await.map_err(&map)?;
        sd.sdo_write(index::SM3_ASSIGN, 0, 1u8).await.map_err(&map)?;

        let limits = bus("drive limits");
        sd.sdo_write(index::MAX_TORQUE, 0, config.max_torque_permille).await.map_err(&limits)?;
        sd.sdo_write(index::QUICK_STOP_OPTION, 0, config.quick_stop_option).await.map_err(&limits)?;
        sd.sdo_write(index::FAULT_REACTION_OPTION, 0, config.fault_reaction_option).await.map_err(&limits)?;
        let rated: u32 = sd.sdo_read(index::RATED_TORQUE, 0).await.map_err(bus("rated torque (0x6076)"))?;
        let config_mnm = config.rated_torque_nm.abs() * 1e3;
        if (f64::from(rated) - config_mnm).abs() > 0.01 * config_mnm.max(1.0) {
            return Err(BringUpError::RatedTorque { drive_mnm: rated, config_nm: config.rated_torque_nm });
        }
        sd.sdo_write(index::MODES_OF_OPERATION, 0, MODE_CST).await.map_err(bus("mode (0x6060)"))?;
        let mode: i8 = sd.sdo_read(index::MODES_DISPLAY, 0).await.map_err(bus("mode display (0x6061)"))?;
        if mode != MODE_CST {
            return Err(BringUpError::Mode(mode));
        }
        if dc {
            sd.set_dc_sync(DcSync::Sync0);
        }
    }
    let group = group.into_pre_op_pdi(md).await.map_err(bus("PRE-OP with process data"))?;
    if dc {
        let dc = DcConfiguration {
            start_delay: Duration::from_millis(10),
            sync0_period: period,
            sync0_shift: Duration::ZERO,
        };
        let group = group.configure_dc_sync(md, dc).await.map_err(bus("distributed clocks (SYNC0)"))?;
        let group = group.into_safe_op(md).await.map_err(bus("PRE-OP -> SAFE-OP"))?;
        Ok(Group::Dc(group.request_into_op(md).await.map_err(bus("request OP"))?))
    } else {
        let group = group.into_safe_op(md).await.map_err(bus("PRE-OP -> SAFE-OP"))?;
        Ok(Group::Free(group.request_into_op(md).await.map_err(bus("request OP"))?))
    }
}
