//! The controller process loop: wake on each estimate, compute the command
//! of the same cycle from the matching state, publish it.
//!
//! Realtime: it sleeps until the next state is due, then polls for the
//! estimate of that cycle; lockstep: it blocks on the estimate event.

use sea_core::msg::{CommandMsg, EstimateMsg, Role, StateMsg};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Stack, Topic};
use sea_ipc::status::StatusReporter;

use crate::stage::ControllerStage;

/// Poll for the estimate for this long after the state is due before blocking, ns.
const SPIN_NS: u64 = 150_000;

/// Run until stopped.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::Controller.name())?;
    let state_rx = stack.receiver::<StateMsg>(Topic::State, 16)?;
    let estimate_rx = stack.receiver::<EstimateMsg>(Topic::Estimate, 16)?;
    let command_tx = stack.sender::<CommandMsg>(Topic::Command)?;
    let mut status = StatusReporter::new(&stack, Role::Controller)?;
    let mut stage = ControllerStage::new(&setup.config)?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut states: Option<StateMsg> = None;
    let mut last_seq: Option<u64> = None;
    let mut last_t_ns: Option<u64> = None;
    while !setup.stop.requested() {
        let Some(estimate) = next_estimate(&estimate_rx, last_t_ns, clock, period_ns, setup)? else { continue };
        // The state of the same cycle (it was published before the estimate).
        while let Some(s) = state_rx.try_next()? {
            states = Some(s);
            if s.seq >= estimate.seq {
                break;
            }
        }
        let Some(state) = states.filter(|s| s.seq == estimate.seq) else {
            status.miss();
            continue;
        };
        if let Some(prev) = last_seq {
            if state.seq != prev + 1 {
                status.miss();
                stage.reseed();
            }
        }
        let command = stage.on_inputs(&state, Some(&estimate), now_ns());
        command_tx.send(command)?;
        status.cycle(command.t_ns.saturating_sub(state.t_ns));
        status.maybe_publish(now_ns(), false)?;
        last_seq = Some(state.seq);
        last_t_ns = Some(state.t_ns);
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

fn next_estimate(
    rx: &Receiver<EstimateMsg>,
    last_state_t_ns: Option<u64>,
    clock: ClockMode,
    period_ns: u64,
    setup: &Setup,
) -> anyhow::Result<Option<EstimateMsg>> {
    if let Some(e) = rx.try_next()? {
        return Ok(Some(e));
    }
    if clock == ClockMode::Realtime {
        if let Some(t) = last_state_t_ns {
            let due = t + period_ns;
            sleep_until(due);
            let give_up = now_ns() + SPIN_NS;
            while now_ns() < give_up && !setup.stop.requested() {
                if let Some(e) = rx.try_next()? {
                    return Ok(Some(e));
                }
                std::hint::spin_loop();
            }
        }
    }
    rx.wait(std::time::Duration::from_millis(50))?;
    Ok(rx.try_next()?)
}
