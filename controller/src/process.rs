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
//! A robot (`[[axis]]`): one controller per axis on its axis's topics, all
//! in the same cycle: axis 0's state paces the loop (drive-io publishes it
//! last), then each axis's command in turn, then every horizon.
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

/// One axis: its controller and its topics.
struct Axis {
    name: String,
    stage: ControllerStage,
    /// The states of axes after the first (axis 0's paces the loop: [`next_message`]).
    states: Option<BySeq<StateMsg>>,
    predictions: BySeq<PredictionMsg>,
    command: Sender<CommandMsg>,
    horizon: Sender<HorizonMsg>,
    params: Receiver<ParamsMsg>,
    setpoint: Receiver<SetpointMsg>,
    ack: Sender<AckMsg>,
    /// This cycle's state, once taken.
    current: Option<StateMsg>,
}

/// Realtime: wait for the message of cycle `seq` until `give_up_ns`;
/// lockstep: until it comes or a stop is requested.
fn take_by<T: sea_ipc::services::Message + sea_core::msg::Sequenced>(
    by: &mut BySeq<T>,
    seq: u64,
    clock: ClockMode,
    give_up_ns: u64,
    setup: &Setup,
) -> anyhow::Result<Option<T>> {
    loop {
        if let Some(p) = by.take(seq)? {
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
            ClockMode::Lockstep => by.receiver().wait(std::time::Duration::from_millis(LOCKSTEP_WAIT_MS))?,
        }
    }
}

impl Axis {
    /// Apply and answer the pending requests; they take effect in cycle `seq`.
    fn requests(&mut self, seq: u64) -> anyhow::Result<()> {
        while let Some(p) = self.params.try_next()? {
            let ack = self.stage.on_params(&p, seq, now_ns());
            self.send_answer(ack)?;
        }
        while let Some(s) = self.setpoint.try_next()? {
            let ack = self.stage.on_setpoint(&s, seq, now_ns());
            self.send_answer(ack)?;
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

    /// Cycle `state.seq`'s command: its prediction (until `give_up_ns`), the
    /// requests, the stage. Returns the command.
    fn command(
        &mut self,
        state: &StateMsg,
        clock: ClockMode,
        give_up_ns: u64,
        setup: &Setup,
    ) -> anyhow::Result<CommandMsg> {
        let prediction = take_by(&mut self.predictions, state.seq, clock, give_up_ns, setup)?;
        self.requests(state.seq)?;
        let command = self.stage.on_inputs(state, prediction.as_ref(), now_ns());
        self.command.send(command)?;
        Ok(command)
    }
}

/// Run until stopped, every axis of the robot in the same cycles.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    // Built before subscribing: states published meanwhile would queue up.
    let stages: Vec<ControllerStage> =
        setup.robot.axes.iter().map(|a| ControllerStage::new(&a.config)).collect::<Result<_, _>>()?;
    let stack = Stack::join(prefix, Role::Controller.name())?;
    let state0: Receiver<StateMsg> = stack.receiver(STAGE_BUFFER)?;
    let mut axes = Vec::with_capacity(stages.len());
    for (i, stage) in stages.into_iter().enumerate() {
        axes.push(Axis {
            name: setup.robot.axes[i].name.clone(),
            stage,
            states: if i == 0 { None } else { Some(BySeq::new(stack.receiver_at(i, STAGE_BUFFER)?)) },
            predictions: BySeq::new(stack.receiver_at(i, STAGE_BUFFER)?),
            command: stack.sender_at(i)?,
            horizon: stack.sender_at(i)?,
            params: stack.receiver_at(i, 4)?,
            setpoint: stack.receiver_at(i, 4)?,
            ack: stack.sender_at(i)?,
            current: None,
        });
    }
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut status = StatusReporter::new(&stack, Role::Controller, period_ns)?;
    status.ready()?;
    let prediction_wait_ns = ((setup.config.stack.prediction_wait_us * 1e3) as u64).min(period_ns);
    let wait = setup.config.stack.controller_wait;
    let mut horizon = HorizonMsg::default();
    let mut next_due: Option<u64> = None;
    let mut last: Option<StateMsg> = None;
    while !setup.stop.requested() {
        let Some(state) = next_message(&state0, next_due, clock, wait, period_ns, setup)? else {
            continue;
        };
        let previous = last.map(|s: StateMsg| (s.seq, s.t_ns));
        status.late(input_lateness(previous, state.seq, state.t_ns, now_ns(), period_ns, 0));
        last = Some(state);
        next_due = Some(state.due_ns + period_ns);
        let give_up = state.t_ns + prediction_wait_ns;
        // drive-io publishes axis 0's state last: the others are in already.
        axes[0].current = Some(state);
        for axis in axes.iter_mut().skip(1) {
            let Some(states) = axis.states.as_mut() else { continue };
            axis.current = take_by(states, state.seq, clock, give_up, setup)?;
        }
        let mut no_estimate = false;
        let mut t_last = state.t_ns;
        for axis in &mut axes {
            let Some(s) = axis.current else { continue };
            let command = axis.command(&s, clock, give_up, setup)?;
            no_estimate |= command.flags & sea_core::msg::COMMAND_FLAG_NO_ESTIMATE != 0;
            t_last = command.t_ns;
        }
        // Off the critical path: the horizons (drive-io needs them from the next cycle on).
        for axis in &mut axes {
            let Some(s) = axis.current.take() else { continue };
            axis.stage.horizon(s.seq, now_ns(), &mut horizon);
            axis.horizon.send(horizon)?;
            if let Some(episode) = axis.stage.take_episode() {
                tracing::warn!(axis = %axis.name, "ran degraded {episode}");
            }
        }
        if no_estimate {
            status.miss();
        }
        status.cycle(t_last.saturating_sub(state.t_ns));
        status.maybe_publish(now_ns(), false)?;
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}
