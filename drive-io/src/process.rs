//! The drive-io process loop: the only clock, for either backend.
//!
//! realtime: cycle k starts at the absolute deadline t0 + k T; the state is
//! published and notified, then the command of cycle k is polled for until
//! `drive.deadline_fraction` of the period has passed (spinning briefly, then
//! sleeping in short absolute steps). The plant integrates the previous torque
//! up to the instant the command arrived and the new one after it.
//! lockstep: the plant advances only once cycle k's command and the
//! supervisor's heartbeat of cycle k have arrived.
//!
//! Torque is applied only while the newest heartbeat is fresh and enables
//! it (see `DriveStage::decide`); a silent supervisor means the safe state.
//!
//! With `drive.backend = "ethercat"` the sample of each cycle is the
//! fieldbus exchange (the fieldbus cycle is this clock); a failed exchange
//! counts as a missed cycle (hold, then the safe state). Operator resets
//! reach the drive as one fault-reset edge each.

use anyhow::Context;
use sea_core::config::DriveBackend;
use sea_core::msg::{CommandMsg, OperatorAction, OperatorMsg, Role, SafetyMsg, StateMsg, STATE_FLAG_BUS_FAULT};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Stack, Topic, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;

use crate::ethercat::actuator::EthercatActuator;
use crate::ethercat::bus::Bus;
use crate::ethercat::link::RawLink;
use crate::stage::{Actuator, DriveStage, Finish};

/// After the polling window, look again every this often (absolute sleeps), ns.
const POLL_STEP_NS: u64 = 10_000;
/// Lockstep on EtherCAT: how long an exchange may take, ns (below a drive's usual 100 ms watchdog).
const LOCKSTEP_EXCHANGE_TIMEOUT_NS: u64 = 50_000_000;
/// Lockstep: how often to look at the stop flag while waiting, ms.
const LOCKSTEP_WAIT_MS: u64 = 50;

/// Run until `cycles` cycles are done (0 = until stopped), on the configured backend.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode, cycles: u64) -> anyhow::Result<()> {
    let config = &setup.config;
    match config.drive.backend {
        DriveBackend::Sim => run_on(setup, prefix, clock, cycles, DriveStage::new(config)),
        DriveBackend::Ethercat => {
            let e = &config.drive.ethercat;
            let link = RawLink::open(&e.interface, std::time::Duration::ZERO)?;
            let bus = Bus::bring_up(e, config.timing.sample_period_s, link)
                .with_context(|| format!("bringing the EtherCAT drive on {} up to OP", e.interface))?;
            tracing::info!("EtherCAT drive on {} in OP", e.interface);
            let mut actuator = EthercatActuator::new(bus, e, config.timing.sample_period_s);
            if clock == ClockMode::Lockstep {
                // No wall-clock cycle to keep: wait for the reply as long as the drive's watchdog allows.
                actuator.bus_mut().set_exchange_timeout_ns(LOCKSTEP_EXCHANGE_TIMEOUT_NS);
            }
            run_on(setup, prefix, clock, cycles, DriveStage::with_actuator(config, actuator))
        }
    }
}

/// The cycle loop around `drive`.
fn run_on<A: Actuator>(
    setup: &Setup,
    prefix: &str,
    clock: ClockMode,
    cycles: u64,
    mut drive: DriveStage<A>,
) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::DriveIo.name())?;
    let state_tx = stack.sender::<StateMsg>(Topic::State)?;
    let command_rx = stack.receiver::<CommandMsg>(Topic::Command, STAGE_BUFFER)?;
    let mut safety = Heartbeats { rx: stack.receiver::<SafetyMsg>(Topic::Safety, STAGE_BUFFER)?, newest: None };
    let operator_rx = stack.receiver::<OperatorMsg>(Topic::Operator, STAGE_BUFFER)?;
    let mut status = StatusReporter::new(&stack, Role::DriveIo)?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let deadline_ns = (setup.config.drive.deadline_fraction * period_ns as f64) as u64;
    let spin_ns = ((setup.config.stack.drive_spin_us * 1e3) as u64).min(deadline_ns);
    let t0 = now_ns() + 20 * period_ns;
    while !setup.stop.requested() && (cycles == 0 || drive.seq() < cycles) {
        let k = drive.seq();
        let start = match clock {
            ClockMode::Realtime => {
                let due = t0 + k * period_ns;
                sleep_until(due);
                now_ns()
            }
            ClockMode::Lockstep => now_ns(),
        };
        while let Some(r) = operator_rx.try_next()? {
            if r.action == OperatorAction::Reset as u32 {
                drive.actuator_mut().operator_reset();
            }
        }
        let state = drive.sample(start);
        state_tx.send(state)?;
        let window = Window { k, start, deadline_ns, spin_ns, period_ns };
        let finish = match clock {
            // No valid measurement this cycle: whatever comes back is not for it.
            _ if state.flags & STATE_FLAG_BUS_FAULT != 0 => Finish::Missed,
            ClockMode::Realtime => wait_realtime(&command_rx, &mut safety, &drive, &window)?,
            ClockMode::Lockstep => match wait_lockstep(&command_rx, &mut safety, k, setup)? {
                Some(c) => drive.decide(Some((c.u_nm, 0.0)), safety.newest.as_ref()),
                None => break,
            },
        };
        match finish {
            Finish::Command { fraction, .. } => status.cycle((fraction * period_ns as f64) as u64),
            Finish::Missed => status.miss(),
            Finish::Disabled => {}
        }
        drive.finish(finish);
        status.maybe_publish(now_ns(), false)?;
    }
    // The state of the cycle after the last one carries the last applied torque.
    state_tx.send(drive.sample(now_ns()))?;
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

/// The supervisor's heartbeats: the newest one received.
struct Heartbeats {
    rx: Receiver<SafetyMsg>,
    newest: Option<SafetyMsg>,
}

impl Heartbeats {
    /// Take in everything received; the newest heartbeat wins.
    fn poll(&mut self) -> anyhow::Result<Option<&SafetyMsg>> {
        while let Some(h) = self.rx.try_next()? {
            self.newest = Some(h);
        }
        Ok(self.newest.as_ref())
    }
}

/// Cycle k's command window.
struct Window {
    k: u64,
    start: u64,
    deadline_ns: u64,
    spin_ns: u64,
    period_ns: u64,
}

fn matching(command_rx: &Receiver<CommandMsg>, k: u64) -> anyhow::Result<Option<CommandMsg>> {
    while let Some(c) = command_rx.try_next()? {
        if c.seq == k {
            return Ok(Some(c));
        }
    }
    Ok(None)
}

/// Poll for the command of cycle k (and a fresh heartbeat) until the deadline.
fn wait_realtime<A: Actuator>(
    command_rx: &Receiver<CommandMsg>,
    safety: &mut Heartbeats,
    drive: &DriveStage<A>,
    w: &Window,
) -> anyhow::Result<Finish> {
    let deadline = w.start + w.deadline_ns;
    let spin_until = w.start + w.spin_ns;
    let mut command: Option<(f64, f64)> = None;
    loop {
        if command.is_none() {
            if let Some(c) = matching(command_rx, w.k)? {
                let fraction = now_ns().saturating_sub(w.start) as f64 / w.period_ns as f64;
                command = Some((c.u_nm, fraction.min(1.0)));
            }
        }
        let enabled = drive.enabled_by(safety.poll()?);
        let now = now_ns();
        if (command.is_some() && enabled) || now >= deadline {
            return Ok(drive.decide(command, safety.newest.as_ref()));
        }
        if now < spin_until {
            std::hint::spin_loop();
        } else {
            sleep_until((now + POLL_STEP_NS).min(deadline));
        }
    }
}

/// Block until cycle k's command and heartbeat are both in (None if stopped).
fn wait_lockstep(
    command_rx: &Receiver<CommandMsg>,
    safety: &mut Heartbeats,
    k: u64,
    setup: &Setup,
) -> anyhow::Result<Option<CommandMsg>> {
    let mut command = None;
    loop {
        if command.is_none() {
            command = matching(command_rx, k)?;
        }
        let heartbeat_in = safety.poll()?.is_some_and(|h| h.seq >= k);
        if command.is_some() && heartbeat_in {
            return Ok(command);
        }
        if setup.stop.requested() {
            return Ok(None);
        }
        let rx_wait = std::time::Duration::from_millis(LOCKSTEP_WAIT_MS);
        if command.is_none() {
            command_rx.wait(rx_wait)?;
        } else {
            safety.rx.wait(rx_wait)?;
        }
    }
}
