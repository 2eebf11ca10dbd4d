//! The observer process loop: wake on each state, publish its estimate.
//!
//! Time-triggered in realtime mode: from the last state's timestamp it knows
//! when the next is due, sleeps on an absolute deadline until just before,
//! then polls briefly; if nothing comes it falls back to blocking on the
//! state event. Parameter requests are picked up between cycles.

use sea_core::msg::{AckMsg, EstimateMsg, ParamsMsg, Role, StateMsg};
use sea_ipc::clock::now_ns;
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Stack, Topic, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;
use sea_ipc::wait::next_message;

use crate::stage::ObserverStage;

/// Run until stopped.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    // Built before subscribing: states published meanwhile would queue up.
    let mut stage = ObserverStage::new(&setup.config)?;
    let stack = Stack::join(prefix, Role::Observer.name())?;
    let state_rx = stack.receiver::<StateMsg>(Topic::State, STAGE_BUFFER)?;
    let params_rx = stack.receiver::<ParamsMsg>(Topic::Params, 4)?;
    let estimate_tx = stack.sender::<EstimateMsg>(Topic::Estimate)?;
    let ack_tx = stack.sender::<AckMsg>(Topic::Ack)?;
    let mut status = StatusReporter::new(&stack, Role::Observer)?;
    status.ready()?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut last: Option<StateMsg> = None;
    while !setup.stop.requested() {
        let Some(state) =
            next_message(&state_rx, last.map(|s| s.t_ns), clock, setup.config.stack.observer_wait, period_ns, setup)?
        else {
            continue;
        };
        if let Some(prev) = &last {
            if state.seq != prev.seq + 1 {
                // A gap (or drive-io restarted): start again from the measured state.
                status.miss();
                stage.reseed();
            }
        }
        while let Some(p) = params_rx.try_next()? {
            let result = stage.apply(&p).map_err(|e| e.to_string());
            if let Err(e) = &result {
                tracing::warn!("parameter request {} refused: {e}", p.request_id);
            }
            let mut ack = AckMsg::answer(Role::Observer, p.request_id, state.seq, now_ns(), result);
            ack.dob_bandwidth_rad_s = stage.observer().bandwidth_rad_s();
            ack_tx.send(ack)?;
        }
        let estimate = stage.on_state(&state, now_ns());
        estimate_tx.send(estimate)?;
        if last.is_some() {
            status.cycle(estimate.t_ns.saturating_sub(state.t_ns));
        }
        status.maybe_publish(now_ns(), false)?;
        last = Some(state);
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}
