//! The drive-io process loop (simulated plant backend): the only clock.
//!
//! realtime: cycle k starts at the absolute deadline t0 + k T; the state is
//! published and notified, then the command of cycle k is polled for until
//! `drive.deadline_fraction` of the period has passed (spinning briefly, then
//! sleeping in short absolute steps). The plant integrates the previous torque
//! up to the instant the command arrived and the new one after it.
//! lockstep: the plant advances only once cycle k's command has arrived.

use sea_core::msg::{CommandMsg, Role, StateMsg};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Stack, Topic, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;

use crate::stage::{DriveStage, Finish};

/// After the polling window, look again every this often (absolute sleeps), ns.
const POLL_STEP_NS: u64 = 10_000;
/// Lockstep: how often to look at the stop flag while waiting, ms.
const LOCKSTEP_WAIT_MS: u64 = 50;

/// Run until `cycles` cycles are done (0 = until stopped).
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode, cycles: u64) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::DriveIo.name())?;
    let state_tx = stack.sender::<StateMsg>(Topic::State)?;
    let command_rx = stack.receiver::<CommandMsg>(Topic::Command, STAGE_BUFFER)?;
    let mut status = StatusReporter::new(&stack, Role::DriveIo)?;
    let mut drive = DriveStage::new(&setup.config);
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
        let state = drive.sample(start);
        state_tx.send(state)?;
        let finish = match clock {
            ClockMode::Realtime => wait_realtime(&command_rx, k, start, deadline_ns, spin_ns, period_ns)?,
            ClockMode::Lockstep => match wait_lockstep(&command_rx, k, setup)? {
                Some(c) => Finish::Command { u_nm: c.u_nm, fraction: 0.0 },
                None => break,
            },
        };
        match finish {
            Finish::Command { fraction, .. } => status.cycle((fraction * period_ns as f64) as u64),
            _ => status.miss(),
        }
        drive.finish(finish);
        status.maybe_publish(now_ns(), false)?;
    }
    // The state of the cycle after the last one carries the last applied torque.
    state_tx.send(drive.sample(now_ns()))?;
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

fn matching(command_rx: &sea_ipc::services::Receiver<CommandMsg>, k: u64) -> anyhow::Result<Option<CommandMsg>> {
    while let Some(c) = command_rx.try_next()? {
        if c.seq == k {
            return Ok(Some(c));
        }
    }
    Ok(None)
}

fn wait_realtime(
    command_rx: &sea_ipc::services::Receiver<CommandMsg>,
    k: u64,
    start: u64,
    deadline_ns: u64,
    spin_ns: u64,
    period_ns: u64,
) -> anyhow::Result<Finish> {
    let deadline = start + deadline_ns;
    let spin_until = start + spin_ns;
    loop {
        if let Some(c) = matching(command_rx, k)? {
            let arrived = now_ns();
            let fraction = (arrived.saturating_sub(start)) as f64 / period_ns as f64;
            return Ok(Finish::Command { u_nm: c.u_nm, fraction: fraction.min(1.0) });
        }
        let now = now_ns();
        if now >= deadline {
            return Ok(Finish::Missed);
        }
        if now < spin_until {
            std::hint::spin_loop();
        } else {
            sleep_until((now + POLL_STEP_NS).min(deadline));
        }
    }
}

fn wait_lockstep(
    command_rx: &sea_ipc::services::Receiver<CommandMsg>,
    k: u64,
    setup: &Setup,
) -> anyhow::Result<Option<CommandMsg>> {
    loop {
        if let Some(c) = matching(command_rx, k)? {
            return Ok(Some(c));
        }
        if setup.stop.requested() {
            return Ok(None);
        }
        command_rx.wait(std::time::Duration::from_millis(LOCKSTEP_WAIT_MS))?;
    }
}
