//! The software EtherCAT device on a network interface: every EtherCAT
//! frame arriving on a raw socket is answered by [`SoftDevice`] and sent
//! back (a real ESC forwards the frame from its port; here the one port
//! answers). Faults can be scheduled: dropped frames, working-counter
//! errors, a drive fault after some exchanges.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use sea_core::Config;
use sea_ipc::clock::now_ns;
use sea_ipc::stop::StopFlag;

use crate::soft_drive::{Faults, SoftDevice};
use ethercat_wire::link::{Answer, LinkError, RawLink, Transport};

/// How long one receive waits before the stop flag is looked at again.
const RECV_WAIT: Duration = Duration::from_millis(20);

/// When the device raises its drive fault.
#[derive(Debug, Clone)]
pub enum FaultTrigger {
    /// After this many process-data exchanges.
    After(u64),
    /// Once this flag is set (a signal to the device, at an instant of the
    /// caller's choosing: once the stack is armed, for instance).
    Flag(Arc<AtomicBool>),
}

/// What the device injects.
#[derive(Debug, Clone, Default)]
pub struct Schedule {
    /// Faults in effect from the start.
    pub faults: Faults,
    /// Raise a drive fault with this error code when the trigger says.
    pub drive_fault: Option<(FaultTrigger, u16)>,
    /// Its cause goes away this many exchanges after it was raised (None:
    /// it stays); the drive stays in Fault until the master's fault reset.
    pub drive_fault_for: Option<u64>,
}

/// What a served run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Served {
    /// Frames answered.
    pub answered: u64,
    /// Frames not answered (dropped, not for the device).
    pub unanswered: u64,
    /// Process-data exchanges.
    pub exchanges: u64,
}

/// The device on an in-process link answers at the time of the call.
impl Answer for SoftDevice {
    fn answer(&mut self, frame: &mut [u8]) -> bool {
        SoftDevice::answer(self, frame, now_ns())
    }
}

/// Answer frames on `interface` until `stop` is requested, as a chain of
/// SubDevices, one per config in order ([`SoftDevice::chain`]); `ready`
/// runs once the socket is open.
pub fn serve(
    configs: &[Config],
    interface: &str,
    schedule: &Schedule,
    stop: &StopFlag,
    ready: impl FnOnce(),
) -> Result<Served, LinkError> {
    let mut link = RawLink::open(interface, RECV_WAIT)?;
    ready();
    let mut device = SoftDevice::chain(configs);
    *device.faults_mut() = schedule.faults.clone();
    let mut buf = Vec::with_capacity(1536);
    let mut served = Served::default();
    // The exchange count the drive fault was raised at.
    let mut raised_at: Option<u64> = None;
    while !stop.requested() {
        let Some(frame) = link.recv()? else { continue };
        buf.clear();
        buf.extend_from_slice(frame);
        if device.answer(&mut buf, now_ns()) {
            link.send(&buf)?;
            served.answered += 1;
        } else {
            served.unanswered += 1;
        }
        served.exchanges = device.exchanges();
        if let Some((trigger, code)) = &schedule.drive_fault {
            let due = match trigger {
                FaultTrigger::After(n) => served.exchanges >= *n,
                FaultTrigger::Flag(f) => f.load(Ordering::Relaxed),
            };
            if raised_at.is_none() && due {
                tracing::warn!("injecting drive fault {code:#06x} after {} exchanges", served.exchanges);
                device.faults_mut().drive_fault = Some(*code);
                raised_at = Some(served.exchanges);
            }
            let cleared = raised_at.zip(schedule.drive_fault_for).is_some_and(|(at, n)| served.exchanges >= at + n);
            if cleared && device.faults().drive_fault.is_some() {
                tracing::warn!("the drive fault's cause is gone (the drive stays in Fault until reset)");
                device.faults_mut().drive_fault = None;
            }
        }
    }
    Ok(served)
}
