//! The observer process loop, off the critical path: for each state x(k),
//! bring the DOb to cycle k, then predict cycle k+1 from the command of
//! cycle k and publish the prediction, which the controller completes with
//! x(k+1) almost a period later.
//!
//! Realtime with `stack.controller_wait = "poll"`: drive-io notifies the
//! state event only once cycle k is closed (its command arrived or the
//! deadline passed), so the observer, blocked on that event, wakes once per
//! cycle with everything it needs and never waits for the command. With
//! `"event"` drive-io notifies at once and the observer waits on the command
//! event (at most one millisecond; iceoryx2 cannot wait shorter). Lockstep:
//! it waits for the command. A missing command is replaced by the last one
//! (the completion corrects any assumed torque exactly). Parameter requests
//! are applied between the two phases and answered on the ack topic.
//!
//! A robot (`[[axis]]`): one observer per axis, each on its axis's topics,
//! all in the same round: every state in (drive-io publishes them all, then
//! notifies on axis 0's topic), then every prediction.

use sea_core::config::WaitMode;
use sea_core::msg::{AckMsg, CommandMsg, ParamsMsg, PredictionMsg, Role, StateMsg};
use sea_ipc::clock::now_ns;
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Sender, Stack, STAGE_BUFFER};
use sea_ipc::status::{input_lateness, StatusReporter};
use sea_ipc::wait::{first_fresh, BySeq, FALLBACK_WAIT_MS};

use crate::stage::ObserverStage;

/// Lockstep: how often to look at the stop flag while waiting for the command, ms.
const LOCKSTEP_WAIT_MS: u64 = 50;

/// One axis: its observer and its topics.
struct Axis {
    stage: ObserverStage,
    state: Receiver<StateMsg>,
    commands: BySeq<CommandMsg>,
    params: Receiver<ParamsMsg>,
    prediction: Sender<PredictionMsg>,
    ack: Sender<AckMsg>,
    /// The last state taken: (seq, t_ns).
    previous: Option<(u64, u64)>,
    /// The state taken this round, until its prediction is made.
    current: Option<StateMsg>,
}

impl Axis {
    /// Phase one for the next state of this axis, if one is in.
    fn take_state(&mut self, status: &mut StatusReporter, period_ns: u64) -> anyhow::Result<bool> {
        // The first state taken is the first fresh one (see `first_fresh`).
        let state = if self.previous.is_some() { self.state.try_next()? } else { first_fresh(&self.state, period_ns)? };
        let Some(state) = state else { return Ok(false) };
        let now = now_ns();
        // Its deadline: the next state, when the prediction is needed.
        status.late(input_lateness(self.previous, state.seq, state.t_ns, now, period_ns, period_ns));
        self.previous = Some((state.seq, state.t_ns));
        if let Some(seed) = self.stage.on_state(&state, now) {
            self.prediction.send(seed)?;
        }
        self.current = Some(state);
        Ok(true)
    }

    /// Requests, then phase two: the prediction of the next cycle from this
    /// cycle's command (waited for as `wait_for_command` says, ms). Returns
    /// whether the command was missing and the stage's latency, ns.
    fn predict(
        &mut self,
        wait_for_command: Option<u64>,
        clock: ClockMode,
        setup: &Setup,
    ) -> anyhow::Result<(bool, Option<u64>)> {
        let Some(state) = self.current.take() else { return Ok((false, None)) };
        while let Some(p) = self.params.try_next()? {
            let ack = self.stage.on_params(&p, state.seq, now_ns());
            if ack.accepted == 0 {
                tracing::warn!("parameter request {} refused: {}", p.request_id, ack.text.as_string());
            }
            self.ack.send(ack)?;
        }
        let mut command = self.commands.take(state.seq)?;
        if let Some(ms) = wait_for_command {
            let lockstep = clock == ClockMode::Lockstep;
            while command.is_none() && !setup.stop.requested() {
                self.commands.receiver().wait(std::time::Duration::from_millis(ms))?;
                command = self.commands.take(state.seq)?;
                if !lockstep {
                    break;
                }
            }
        }
        let mut latency = None;
        if let Some(p) = self.stage.predict(command.as_ref(), now_ns()) {
            self.prediction.send(p)?;
            latency = Some(p.t_ns.saturating_sub(state.t_ns));
        }
        Ok((command.is_none(), latency))
    }
}

/// Run until stopped, every axis of the robot in the same cycles.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    // Built before subscribing: states published meanwhile would queue up.
    let stages: Vec<ObserverStage> =
        setup.robot.axes.iter().map(|a| ObserverStage::new(&a.config)).collect::<Result<_, _>>()?;
    let stack = Stack::join(prefix, Role::Observer.name())?;
    let mut axes = Vec::with_capacity(stages.len());
    for (i, stage) in stages.into_iter().enumerate() {
        axes.push(Axis {
            stage,
            state: stack.receiver_at(i, STAGE_BUFFER)?,
            commands: BySeq::new(stack.receiver_at(i, STAGE_BUFFER)?),
            params: stack.receiver_at(i, 4)?,
            prediction: stack.sender_at(i)?,
            ack: stack.sender_at(i)?,
            previous: None,
            current: None,
        });
    }
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut status = StatusReporter::new(&stack, Role::Observer, period_ns)?;
    status.ready()?;
    let wait_for_command = match clock {
        ClockMode::Lockstep => Some(LOCKSTEP_WAIT_MS),
        ClockMode::Realtime if setup.config.stack.controller_wait == WaitMode::Event => Some(FALLBACK_WAIT_MS),
        ClockMode::Realtime => None,
    };
    while !setup.stop.requested() {
        // drive-io publishes every axis's state before it notifies (on axis 0's topic).
        let mut any = false;
        for axis in &mut axes {
            any |= axis.take_state(&mut status, period_ns)?;
        }
        if !any {
            axes[0].state.wait(std::time::Duration::from_millis(FALLBACK_WAIT_MS))?;
            continue;
        }
        // One cycle of the robot: a miss if any axis's command was missing,
        // the latency of the last prediction.
        let (mut missed, mut latency) = (false, None);
        for axis in &mut axes {
            let (m, l) = axis.predict(wait_for_command, clock, setup)?;
            missed |= m;
            latency = latency.max(l);
        }
        if missed {
            status.miss();
        }
        if let Some(l) = latency {
            status.cycle(l);
        }
        status.maybe_publish(now_ns(), false)?;
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}
