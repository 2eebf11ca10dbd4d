//! The controller process loop, on the critical path with drive-io: take
//! the state x(k), complete the observer's prediction of cycle k with it,
//! publish the command, then the horizon of the next cycles (drive-io needs
//! it only from the next cycle on, so it is off the path).
//!
//! Realtime: it waits for the state as `[stack] controller_wait` says
//! (`poll`: sleep until `wake_lead_us` before it is due, then poll shared
//! memory); a prediction not in yet is looked for until
//! `stack.prediction_wait_us` after the sample instant, then the stage
//! extrapolates (counted as a miss). Every state gets its command, late ones
//! included, so the record is complete. Lockstep: it always waits for the
//! prediction.
//!
//! Parameter and setpoint requests are applied between cycles and answered
//! on the ack topic (refused requests change nothing). Spells without a
//! complete estimate are logged once each, when they end.

use sea_core::msg::{AckMsg, CommandMsg, HorizonMsg, ParamsMsg, PredictionMsg, Role, SetpointMsg, StateMsg};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Sender, Stack, STAGE_BUFFER};
use sea_ipc::status::{input_lateness, StatusReporter};
use sea_ipc::wait::{next_message, BySeq};

use crate::stage::ControllerStage;

/// Lockstep: how often to look at the stop flag while waiting for the prediction, ms.
const LOCKSTEP_WAIT_MS: u64 = 50;
/// Realtime: look for a late prediction this often, ns.
const POLL_STEP_NS: u64 = 5_000;

struct Ports {
    state: Receiver<StateMsg>,
    predictions: BySeq<PredictionMsg>,
    command: Sender<CommandMsg>,
    horizon: Sender<HorizonMsg>,
    params: Receiver<ParamsMsg>,
    setpoint: Receiver<SetpointMsg>,
    ack: Sender<AckMsg>,
}

impl Ports {
    /// The prediction of cycle `seq`: realtime, until `give_up_ns`; lockstep,
    /// until it comes or a stop is requested.
    fn prediction(
        &mut self,
        seq: u64,
        clock: ClockMode,
        give_up_ns: u64,
        setup: &Setup,
    ) -> anyhow::Result<Option<PredictionMsg>> {
        loop {
            if let Some(p) = self.predictions.take(seq)? {
                return Ok(Some(p));
            }
            match clock {
                ClockMode::Realtime => {
                    let now = now_ns();
                    if now >= give_up_ns {
                        return Ok(None);
                    }
                    sleep_until((now + POLL_STEP_NS).min(give_up_ns));
                }
                ClockMode::Lockstep if setup.stop.requested() => return Ok(None),
                ClockMode::Lockstep => {
                    self.predictions.receiver().wait(std::time::Duration::from_millis(LOCKSTEP_WAIT_MS))?
                }
            }
        }
    }

    /// Apply and answer the pending requests; they take effect in cycle `seq`.
    fn requests(&self, stage: &mut ControllerStage, seq: u64) -> anyhow::Result<()> {
        while let Some(p) = self.params.try_next()? {
            self.send_answer(stage.on_params(&p, seq, now_ns()))?;
        }
        while let Some(s) = self.setpoint.try_next()? {
            self.send_answer(stage.on_setpoint(&s, seq, now_ns()))?;
        }
        Ok(())
    }

    fn send_answer(&self, ack: AckMsg) -> anyhow::Result<()> {
        if ack.accepted == 0 {
            tracing::warn!("request {} refused: {}", ack.request_id, ack.text.as_string());
        }
        self.ack.send(ack)?;
        Ok(())
    }
}

/// Run until stopped.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    // Built before subscribing: states published meanwhile would queue up.
    let mut stage = ControllerStage::new(&setup.config)?;
    let stack = Stack::join(prefix, Role::Controller.name())?;
    let mut ports = Ports {
        state: stack.receiver(STAGE_BUFFER)?,
        predictions: BySeq::new(stack.receiver(STAGE_BUFFER)?),
        command: stack.sender()?,
        horizon: stack.sender()?,
        params: stack.receiver(4)?,
        setpoint: stack.receiver(4)?,
        ack: stack.sender()?,
    };
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut status = StatusReporter::new(&stack, Role::Controller, period_ns)?;
    status.ready()?;
    let prediction_wait_ns = ((setup.config.stack.prediction_wait_us * 1e3) as u64).min(period_ns);
    let wait = setup.config.stack.controller_wait;
    let mut horizon = HorizonMsg::default();
    let mut next_due: Option<u64> = None;
    let mut last: Option<StateMsg> = None;
    while !setup.stop.requested() {
        let Some(state) = next_message(&ports.state, next_due, clock, wait, period_ns, setup)? else {
            continue;
        };
        let previous = last.map(|s: StateMsg| (s.seq, s.t_ns));
        status.late(input_lateness(previous, state.seq, state.t_ns, now_ns(), period_ns, 0));
        last = Some(state);
        next_due = Some(state.due_ns + period_ns);
        let prediction = ports.prediction(state.seq, clock, state.t_ns + prediction_wait_ns, setup)?;
        ports.requests(&mut stage, state.seq)?;
        let command = stage.on_inputs(&state, prediction.as_ref(), now_ns());
        ports.command.send(command)?;
        stage.horizon(state.seq, now_ns(), &mut horizon);
        ports.horizon.send(horizon)?;
        if command.flags & sea_core::msg::COMMAND_FLAG_NO_ESTIMATE != 0 {
            status.miss();
        }
        status.cycle(command.t_ns.saturating_sub(state.t_ns));
        if let Some(episode) = stage.take_episode() {
            tracing::warn!("ran degraded {episode}");
        }
        status.maybe_publish(now_ns(), false)?;
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}
