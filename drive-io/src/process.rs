//! The drive-io process loop: the only clock, for either backend.
//!
//! realtime: cycle k starts at its absolute deadline (`due`, every period);
//! the state is published, then the command of cycle k is polled for until
//! `drive.deadline_fraction` of the period after `due` (spinning briefly,
//! then sleeping in short absolute steps). The plant integrates the
//! provisional torque (the horizon's, see `DriveStage`) up to the instant
//! the command arrived and the command after it. A wake-up more than a
//! period late (a stall of this process) skips the periods it slept
//! through, counted as misses, instead of catching up in a burst.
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
//!
//! A robot (`[[axis]]`): one drive per axis (the simulated plant each, or
//! one drive each on one EtherCAT segment, exchanged in one frame), all
//! sampled in axis order, published (one message), decided and applied in
//! the same cycle, each axis on its own heartbeat.

use anyhow::Context;
use sea_core::config::{DriveBackend, WaitMode};
use sea_core::msg::{
    Axes, CommandMsg, HorizonMsg, OperatorAction, OperatorMsg, Role, SafetyMsg, StateMsg, STATE_FLAG_BUS_FAULT,
    STATE_FLAG_END,
};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Stack, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;
use sea_ipc::wait::BySeq;

use crate::ethercat::actuator::EthercatActuator;
use crate::ethercat::bus::Bus;
use crate::stage::{Actuator, DriveStage, Finish};
use ethercat_wire::link::RawLink;

/// After the polling window, look again every this often (absolute sleeps), ns.
const POLL_STEP_NS: u64 = 10_000;
/// Lockstep on EtherCAT: how long an exchange may take, ns (below a drive's usual 100 ms watchdog).
const LOCKSTEP_EXCHANGE_TIMEOUT_NS: u64 = 50_000_000;
/// Lockstep: how often to look at the stop flag while waiting, ms.
const LOCKSTEP_WAIT_MS: u64 = 50;
/// A cycle that began late still gives its command this long, ns.
const MIN_WINDOW_NS: u64 = 25_000;

/// Run until `cycles` cycles are done (0 = until stopped), on the configured backend.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode, cycles: u64) -> anyhow::Result<()> {
    let config = &setup.config;
    match config.drive.backend {
        DriveBackend::Sim => run_on(setup, prefix, clock, cycles, || {
            Ok(setup.robot.axes.iter().map(|a| DriveStage::new(&a.config)).collect())
        }),
        DriveBackend::Ethercat => run_on(setup, prefix, clock, cycles, || {
            // One segment: every axis's drive on the first axis's interface, in the order of the line.
            let e = &config.drive.ethercat;
            let configs: Vec<_> = setup.robot.axes.iter().map(|a| a.config.drive.ethercat.clone()).collect();
            let link = RawLink::open(&e.interface, std::time::Duration::ZERO)?;
            let mut bus = Bus::bring_up_line(&configs, config.timing.sample_period_s, link).with_context(|| {
                format!("bringing the {} EtherCAT drive(s) on {} up to OP", configs.len(), e.interface)
            })?;
            tracing::info!("{} EtherCAT drive(s) on {} in OP", configs.len(), e.interface);
            if clock == ClockMode::Lockstep {
                // No wall-clock cycle to keep: wait for the reply as long as the drive's watchdog allows.
                bus.set_exchange_timeout_ns(LOCKSTEP_EXCHANGE_TIMEOUT_NS);
            }
            let actuators = EthercatActuator::line(bus, &configs, config.timing.sample_period_s);
            Ok(setup
                .robot
                .axes
                .iter()
                .zip(actuators)
                .map(|(a, act)| DriveStage::with_actuator(&a.config, act))
                .collect())
        }),
    }
}

/// One axis: its drive and what its cycle holds.
struct Axis<A> {
    drive: DriveStage<A>,
    /// This cycle's command (torque, arrival fraction), once in.
    command: Option<(f64, f64)>,
    /// Its `COMMAND_FLAG_*` bits.
    command_flags: u32,
    /// How this cycle ends, once decided.
    finish: Option<Finish>,
}

/// The cycle loop around the drives `make_drives` builds (one per axis).
/// The stack is joined and every port opened first (joining removes dead
/// nodes' files, which can take a few hundred ms), so a drive brought up to
/// OP gets its first exchange within the clock's start lead, well inside its
/// watchdog. Every axis is sampled, published (one message), decided and
/// applied in the same cycle.
fn run_on<A: Actuator>(
    setup: &Setup,
    prefix: &str,
    clock: ClockMode,
    cycles: u64,
    make_drives: impl FnOnce() -> anyhow::Result<Vec<DriveStage<A>>>,
) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::DriveIo.name())?;
    let state_tx = stack.sender::<Axes<StateMsg>>()?;
    let mut commands = BySeq::new(stack.receiver::<Axes<CommandMsg>>(STAGE_BUFFER)?);
    let horizon_rx = stack.receiver::<Axes<HorizonMsg>>(4)?;
    let mut safety = Heartbeats { rx: stack.receiver::<Axes<SafetyMsg>>(STAGE_BUFFER)?, newest: None };
    let operator_rx = stack.receiver::<OperatorMsg>(STAGE_BUFFER)?;
    let period_ns = setup.config.timing.period_ns();
    let mut status = StatusReporter::new(&stack, Role::DriveIo, period_ns)?;
    let mut axes: Vec<Axis<A>> =
        make_drives()?.into_iter().map(|drive| Axis { drive, command: None, command_flags: 0, finish: None }).collect();
    let mut states = Axes::<StateMsg>::new(axes.len());
    let deadline_ns = (setup.config.drive.deadline_fraction * period_ns as f64) as u64;
    let spin_ns = ((setup.config.stack.drive_spin_us * 1e3) as u64).min(deadline_ns);
    // Waiters on the state event: in lockstep and with an event-driven
    // controller, at once; otherwise only the observer, which wants the
    // cycle closed (its command in, or the deadline past): notified then,
    // off the critical path.
    let notify_at_once = clock == ClockMode::Lockstep || setup.config.stack.controller_wait == WaitMode::Event;
    let mut due = now_ns() + 20 * period_ns;
    while !setup.stop.requested() && (cycles == 0 || axes[0].drive.seq() < cycles) {
        let k = axes[0].drive.seq();
        let start = match clock {
            ClockMode::Realtime => {
                sleep_until(due);
                let now = now_ns();
                let late = now.saturating_sub(due);
                status.late(late);
                if late >= period_ns {
                    // A stall of this process (or a stop): the periods it slept
                    // through are lost (the simulated plant was frozen with it);
                    // go on from now rather than in a burst.
                    let skipped = late / period_ns;
                    for a in &mut axes {
                        a.drive.skipped(skipped);
                    }
                    due += skipped * period_ns;
                }
                now
            }
            ClockMode::Lockstep => {
                due = now_ns();
                due
            }
        };
        while let Some(r) = operator_rx.try_next()? {
            if r.action == OperatorAction::Reset as u32 {
                for a in &mut axes {
                    a.drive.actuator_mut().operator_reset();
                }
            }
        }
        for (a, s) in axes.iter_mut().zip(states.axes.iter_mut()) {
            *s = a.drive.sample(start, due);
            a.command = None;
            a.command_flags = 0;
            // No valid measurement this cycle: whatever comes back is not for it.
            a.finish = (s.flags & STATE_FLAG_BUS_FAULT != 0).then_some(Finish::Missed);
        }
        state_tx.publish(states)?;
        // The first cycle of a run: nobody knows the schedule yet, so wake the
        // waiters at once (they poll from then on).
        if notify_at_once || k == 0 {
            state_tx.notify()?;
        }
        // The horizons (needed only if this cycle's command is missing), after
        // the state: off the path from the sample to the command.
        while let Some(h) = horizon_rx.try_next()? {
            for (a, h) in axes.iter_mut().zip(h.as_slice()) {
                a.drive.offer_horizon(h);
            }
        }
        let deadline = (due + deadline_ns).max(start + MIN_WINDOW_NS);
        let window = Window { k, start, deadline, spin_ns, period_ns };
        let done = match clock {
            ClockMode::Realtime => {
                wait_realtime(&mut axes, &mut commands, &mut safety, &window)?;
                true
            }
            ClockMode::Lockstep => wait_lockstep(&mut axes, &mut commands, &mut safety, k, setup)?,
        };
        if !done {
            break;
        }
        let mut fraction: Option<f64> = None;
        let mut missed = false;
        for a in &mut axes {
            let finish = a.finish.unwrap_or(Finish::Missed);
            match finish {
                Finish::Command { fraction: f, .. } => fraction = Some(fraction.map_or(f, |g: f64| g.max(f))),
                Finish::Missed => missed = true,
                Finish::Disabled => {}
            }
            a.drive.finish(finish);
        }
        // Every cycle counts, in the safe state too (the rate the dashboard
        // shows is drive-io's, tripped or not); a latency only where a command came.
        match fraction {
            Some(f) if !missed => status.cycle((f * period_ns as f64) as u64),
            _ => status.cycle_unmeasured(),
        }
        if missed {
            status.miss();
        }
        if !notify_at_once {
            state_tx.notify()?;
        }
        due += period_ns;
        status.maybe_publish(now_ns(), false)?;
    }
    // The state of the cycle after the last one carries the last applied
    // torque, and says the run ends here.
    let now = now_ns();
    for (a, s) in axes.iter_mut().zip(states.axes.iter_mut()) {
        *s = a.drive.sample(now, now);
        s.flags |= STATE_FLAG_END;
    }
    state_tx.send(states)?;
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

/// The supervisor's heartbeats: the newest one received (every axis's).
struct Heartbeats {
    rx: Receiver<Axes<SafetyMsg>>,
    newest: Option<Axes<SafetyMsg>>,
}

impl Heartbeats {
    /// Take in everything received; the newest heartbeats win.
    fn poll(&mut self) -> anyhow::Result<()> {
        while let Some(h) = self.rx.try_next()? {
            self.newest = Some(h);
        }
        Ok(())
    }

    /// Axis `i`'s newest heartbeat.
    fn of(&self, i: usize) -> Option<&SafetyMsg> {
        self.newest.as_ref().and_then(|h| h.get(i))
    }
}

/// Cycle k's command window.
struct Window {
    k: u64,
    start: u64,
    deadline: u64,
    spin_ns: u64,
    period_ns: u64,
}

/// Poll for the commands of cycle k (and fresh heartbeats) until the
/// deadline: each axis is decided as soon as its command is in and torque is
/// enabled, the rest at the deadline.
fn wait_realtime<A: Actuator>(
    axes: &mut [Axis<A>],
    commands: &mut BySeq<Axes<CommandMsg>>,
    safety: &mut Heartbeats,
    w: &Window,
) -> anyhow::Result<()> {
    let spin_until = w.start + w.spin_ns;
    let mut command: Option<Axes<CommandMsg>> = None;
    let mut arrived = 0.0;
    loop {
        if command.is_none() {
            command = commands.take(w.k)?;
            let fraction = now_ns().saturating_sub(w.start) as f64 / w.period_ns as f64;
            arrived = fraction.min(1.0);
        }
        safety.poll()?;
        let mut open = 0;
        for (i, a) in axes.iter_mut().enumerate().filter(|(_, a)| a.finish.is_none()) {
            if a.command.is_none() {
                let c = command.as_ref().and_then(|c| c.get(i));
                a.command = c.map(|c| (c.u_nm, arrived));
                a.command_flags = c.map_or(0, |c| c.flags);
            }
            if a.command.is_some() && a.drive.enabled_by(safety.of(i)) {
                a.finish = Some(a.drive.decide(a.command, safety.of(i)).unless_disabled(a.command_flags));
            } else {
                open += 1;
            }
        }
        let now = now_ns();
        if open == 0 {
            return Ok(());
        }
        if now >= w.deadline {
            for (i, a) in axes.iter_mut().enumerate().filter(|(_, a)| a.finish.is_none()) {
                a.finish = Some(a.drive.decide(a.command, safety.of(i)).unless_disabled(a.command_flags));
            }
            return Ok(());
        }
        if now < spin_until {
            std::hint::spin_loop();
        } else {
            sleep_until((now + POLL_STEP_NS).min(w.deadline));
        }
    }
}

/// Block until cycle k's commands and heartbeats are in, and decide every
/// axis (false if stopped).
fn wait_lockstep<A: Actuator>(
    axes: &mut [Axis<A>],
    commands: &mut BySeq<Axes<CommandMsg>>,
    safety: &mut Heartbeats,
    k: u64,
    setup: &Setup,
) -> anyhow::Result<bool> {
    let mut command = None;
    loop {
        if command.is_none() {
            command = commands.take(k)?;
        }
        safety.poll()?;
        let heartbeat_in = safety.of(0).is_some_and(|h| h.seq >= k);
        if let (Some(c), true) = (command, heartbeat_in) {
            for (i, a) in axes.iter_mut().enumerate().filter(|(_, a)| a.finish.is_none()) {
                let u = c.get(i).map(|c| (c.u_nm, 0.0));
                let flags = c.get(i).map_or(0, |c| c.flags);
                a.finish = Some(a.drive.decide(u, safety.of(i)).unless_disabled(flags));
            }
            return Ok(true);
        }
        if setup.stop.requested() {
            return Ok(false);
        }
        let rx_wait = std::time::Duration::from_millis(LOCKSTEP_WAIT_MS);
        if command.is_none() {
            commands.receiver().wait(rx_wait)?;
        } else {
            safety.rx.wait(rx_wait)?;
        }
    }
}
