//! The controller process loop: wake on each state, take the estimate of
//! the same cycle, compute the command, publish it.
//!
//! Realtime: it waits for the state as `[stack] controller_wait` says, then
//! looks for the estimate of the same cycle (sleeping in short absolute
//! steps, never spinning: two CPUs are shared by four processes) until
//! `stack.estimate_wait_us` after the state's sample instant; without one it
//! computes anyway (the last estimate fades out, the command is flagged).
//! Every state gets its command, late ones included, so the record is complete.
//! After three cycles in a row without, the observer counts as lost and the
//! controller stops waiting for it until estimates come again. Lockstep: it
//! always waits for the estimate.
//!
//! Parameter and setpoint requests are applied between cycles and answered
//! on the ack topic (refused requests change nothing).

use sea_core::msg::{AckMsg, CommandMsg, EstimateMsg, ParamsMsg, Role, SetpointMsg, StateMsg};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Sender, Stack, Topic, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;
use sea_ipc::wait::next_message;

use crate::stage::ControllerStage;

/// Cycles in a row without an estimate after which the observer counts as lost.
const LOST_AFTER: u32 = 3;
/// Lockstep: how often to look at the stop flag while waiting for the estimate, ms.
const LOCKSTEP_WAIT_MS: u64 = 50;
/// Realtime: look for the estimate this often, ns.
const POLL_STEP_NS: u64 = 10_000;

struct Ports {
    state: Receiver<StateMsg>,
    estimate: Receiver<EstimateMsg>,
    command: Sender<CommandMsg>,
    params: Receiver<ParamsMsg>,
    setpoint: Receiver<SetpointMsg>,
    ack: Sender<AckMsg>,
}

impl Ports {
    /// The estimate of cycle `seq` if it is in (older ones are dropped);
    /// `alive` is set when one of the cycle before shows up.
    fn estimate_of(&self, seq: u64, alive: &mut bool) -> anyhow::Result<Option<EstimateMsg>> {
        while let Some(e) = self.estimate.try_next()? {
            *alive |= e.seq + 1 >= seq;
            if e.seq == seq {
                return Ok(Some(e));
            }
        }
        Ok(None)
    }

    /// Wait for the estimate of `seq`: realtime, until `give_up_ns` (not at
    /// all while the observer is `lost`, unless a recent estimate shows it is
    /// back); lockstep, until it comes or a stop is requested.
    fn wait_estimate(
        &self,
        seq: u64,
        clock: ClockMode,
        give_up_ns: u64,
        lost: bool,
        setup: &Setup,
    ) -> anyhow::Result<Option<EstimateMsg>> {
        let mut alive = !lost;
        loop {
            if let Some(e) = self.estimate_of(seq, &mut alive)? {
                return Ok(Some(e));
            }
            let now = now_ns();
            match clock {
                ClockMode::Realtime if !alive || now >= give_up_ns => return Ok(None),
                ClockMode::Realtime => sleep_until((now + POLL_STEP_NS).min(give_up_ns)),
                ClockMode::Lockstep if setup.stop.requested() => return Ok(None),
                ClockMode::Lockstep => self.estimate.wait(std::time::Duration::from_millis(LOCKSTEP_WAIT_MS))?,
            }
        }
    }

    /// Apply and answer the pending requests; they take effect in cycle `seq`.
    fn requests(&self, stage: &mut ControllerStage, seq: u64) -> anyhow::Result<()> {
        while let Some(p) = self.params.try_next()? {
            let result = stage.apply(&p).map_err(|e| e.to_string());
            self.answer(stage, p.request_id, seq, result)?;
        }
        while let Some(s) = self.setpoint.try_next()? {
            let result = stage.set_reference(&s, seq).map_err(|e| e.to_string());
            self.answer(stage, s.request_id, seq, result)?;
        }
        Ok(())
    }

    fn answer(&self, stage: &ControllerStage, id: u64, seq: u64, result: Result<(), String>) -> anyhow::Result<()> {
        if let Err(e) = &result {
            tracing::warn!("request {id} refused: {e}");
        }
        let mut ack = AckMsg::answer(Role::Controller, id, seq, now_ns(), result);
        ack.poles_rad_s = stage.poles_rad_s();
        ack.controller = stage.controller_index();
        self.ack.send(ack)?;
        Ok(())
    }
}

/// Run until stopped.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    // Built before subscribing: states published meanwhile would queue up.
    let mut stage = ControllerStage::new(&setup.config)?;
    let stack = Stack::join(prefix, Role::Controller.name())?;
    let ports = Ports {
        state: stack.receiver(Topic::State, STAGE_BUFFER)?,
        estimate: stack.receiver(Topic::Estimate, STAGE_BUFFER)?,
        command: stack.sender(Topic::Command)?,
        params: stack.receiver(Topic::Params, 4)?,
        setpoint: stack.receiver(Topic::Setpoint, 4)?,
        ack: stack.sender(Topic::Ack)?,
    };
    let mut status = StatusReporter::new(&stack, Role::Controller)?;
    status.ready()?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let estimate_wait_ns = ((setup.config.stack.estimate_wait_us * 1e3) as u64).min(period_ns);
    let wait = setup.config.stack.controller_wait;
    let mut last: Option<StateMsg> = None;
    let mut without_estimate = 0u32;
    while !setup.stop.requested() {
        let Some(state) = next_message(&ports.state, last.map(|s| s.t_ns), clock, wait, period_ns, setup)? else {
            continue;
        };
        let lost = without_estimate >= LOST_AFTER;
        let give_up = state.t_ns + estimate_wait_ns;
        let estimate = ports.wait_estimate(state.seq, clock, give_up, lost, setup)?;
        match (&estimate, without_estimate >= LOST_AFTER) {
            (Some(_), true) => tracing::warn!(seq = state.seq, "observer back: disturbance estimates again"),
            (None, false) if without_estimate + 1 == LOST_AFTER => {
                tracing::warn!(seq = state.seq, "observer lost: continuing without disturbance estimates")
            }
            _ => {}
        }
        without_estimate = if estimate.is_some() { 0 } else { without_estimate.saturating_add(1) };
        if estimate.is_none() {
            status.miss();
        }
        if let Some(prev) = &last {
            if state.seq != prev.seq + 1 {
                // A gap (or drive-io restarted): start again from the measured state.
                status.miss();
                stage.reseed();
            }
        }
        ports.requests(&mut stage, state.seq)?;
        let command = stage.on_inputs(&state, estimate.as_ref(), now_ns());
        ports.command.send(command)?;
        if last.is_some() {
            status.cycle(command.t_ns.saturating_sub(state.t_ns));
        }
        status.maybe_publish(now_ns(), false)?;
        last = Some(state);
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}
