//! The controller process loop: wake on each estimate, compute the command
//! of the same cycle from the matching state, publish it.
//!
//! Realtime: it sleeps until the next state is due, then polls for the
//! estimate of that cycle; lockstep: it blocks on the estimate event.

use sea_core::msg::{CommandMsg, EstimateMsg, ParamsMsg, Role, StateMsg};
use sea_ipc::clock::now_ns;
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Stack, Topic, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;
use sea_ipc::wait::next_message;

use crate::stage::ControllerStage;

/// How long to wait for the state of an estimate's cycle to arrive, ns.
const STATE_GRACE_NS: u64 = 2_000_000;

/// Run until stopped.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::Controller.name())?;
    let state_rx = stack.receiver::<StateMsg>(Topic::State, STAGE_BUFFER)?;
    let estimate_rx = stack.receiver::<EstimateMsg>(Topic::Estimate, STAGE_BUFFER)?;
    let command_tx = stack.sender::<CommandMsg>(Topic::Command)?;
    let params_rx = stack.receiver::<ParamsMsg>(Topic::Params, 4)?;
    let mut status = StatusReporter::new(&stack, Role::Controller)?;
    let mut stage = ControllerStage::new(&setup.config)?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut states: Option<StateMsg> = None;
    let mut last_seq: Option<u64> = None;
    let mut last_t_ns: Option<u64> = None;
    while !setup.stop.requested() {
        let Some(estimate) =
            next_message(&estimate_rx, last_t_ns, clock, setup.config.stack.controller_wait, period_ns, setup)?
        else {
            continue;
        };
        // The state of the same cycle. It was published before the estimate,
        // but drive-io fills its subscribers' queues one after the other and
        // may be preempted in between, so give it a bounded moment to land.
        let give_up = now_ns() + STATE_GRACE_NS;
        loop {
            while let Some(s) = state_rx.try_next()? {
                states = Some(s);
                if s.seq >= estimate.seq {
                    break;
                }
            }
            if states.is_some_and(|s| s.seq >= estimate.seq) || now_ns() >= give_up {
                break;
            }
            std::hint::spin_loop();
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
        if let Some(p) = params_rx.latest()? {
            if let Err(e) = stage.apply(&p) {
                tracing::warn!("parameter request {} refused: {e}", p.request_id);
            }
        }
        let command = stage.on_inputs(&state, Some(&estimate), now_ns());
        command_tx.send(command)?;
        if last_seq.is_some() {
            status.cycle(command.t_ns.saturating_sub(state.t_ns));
        }
        status.maybe_publish(now_ns(), false)?;
        last_seq = Some(state.seq);
        last_t_ns = Some(state.t_ns);
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}
