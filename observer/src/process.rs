//! The observer process loop: wake on each state, publish its estimate.
//!
//! Time-triggered in realtime mode: from the last state's timestamp it knows
//! when the next is due, sleeps on an absolute deadline until just before,
//! then polls briefly; if nothing comes it falls back to blocking on the
//! state event. Parameter requests are picked up between cycles.

use sea_core::msg::{EstimateMsg, ParamsMsg, Role, StateMsg};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Stack, Topic};
use sea_ipc::status::StatusReporter;

use crate::stage::ObserverStage;

/// Wake this long before the next state is due, ns.
pub const LEAD_NS: u64 = 30_000;
/// Poll for this long after waking before blocking on the event, ns.
pub const SPIN_NS: u64 = 150_000;

/// Run until stopped.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::Observer.name())?;
    let state_rx = stack.receiver::<StateMsg>(Topic::State, 16)?;
    let params_rx = stack.receiver::<ParamsMsg>(Topic::Params, 4)?;
    let estimate_tx = stack.sender::<EstimateMsg>(Topic::Estimate)?;
    let mut status = StatusReporter::new(&stack, Role::Observer)?;
    let mut stage = ObserverStage::new(&setup.config)?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut last: Option<StateMsg> = None;
    while !setup.stop.requested() {
        let Some(state) = next_state(&state_rx, last.as_ref(), clock, period_ns, setup)? else { continue };
        if let Some(prev) = &last {
            if state.seq != prev.seq + 1 {
                // A gap (or drive-io restarted): start again from the measured state.
                status.miss();
                stage.reseed();
            }
        }
        if let Some(p) = params_rx.latest()? {
            if let Err(e) = stage.apply(&p) {
                tracing::warn!("parameter request {} refused: {e}", p.request_id);
            }
        }
        let estimate = stage.on_state(&state, now_ns());
        estimate_tx.send(estimate)?;
        status.cycle(estimate.t_ns.saturating_sub(state.t_ns));
        status.maybe_publish(now_ns(), false)?;
        last = Some(state);
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

/// The next state after `last`, waiting as the clock mode says; None if
/// nothing arrived in this round (the caller re-checks the stop flag).
pub fn next_state(
    rx: &Receiver<StateMsg>,
    last: Option<&StateMsg>,
    clock: ClockMode,
    period_ns: u64,
    setup: &Setup,
) -> anyhow::Result<Option<StateMsg>> {
    if let Some(s) = rx.try_next()? {
        return Ok(Some(s));
    }
    if clock == ClockMode::Realtime {
        if let Some(prev) = last {
            let due = prev.t_ns + period_ns;
            sleep_until(due.saturating_sub(LEAD_NS));
            let give_up = now_ns().max(due) + SPIN_NS;
            while now_ns() < give_up && !setup.stop.requested() {
                if let Some(s) = rx.try_next()? {
                    return Ok(Some(s));
                }
                std::hint::spin_loop();
            }
        }
    }
    rx.wait(std::time::Duration::from_millis(50))?;
    Ok(rx.try_next()?)
}
