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
//! A robot (`[[axis]]`): one controller per axis, all in the same cycle:
//! the states of every axis come in one message, the commands go out in one,
//! then the horizons in one; a request names its axis or all.
//!
//! Parameter and setpoint requests, and applications' streamed references
//! (`controller::stream`), are applied between cycles; requests are
//! answered on the ack topic, references only when refused (refused ones
//! change nothing; an application's silence is logged once). Spells without a
//! complete estimate are logged once each, when they end.

use sea_core::msg::{
    answer_on_axes, AckMsg, Axes, CommandMsg, HorizonMsg, ParamsMsg, PredictionMsg, ReferenceMode, ReferenceMsg, Role,
    SetpointMsg, StateMsg, StreamMsg, Text, COMMAND_FLAG_NO_ESTIMATE,
};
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
/// What drives each axis is published this often (and when its owner changes), ns.
const STREAM_STATUS_NS: u64 = 100_000_000;

struct Ports {
    state: Receiver<Axes<StateMsg>>,
    predictions: BySeq<Axes<PredictionMsg>>,
    command: Sender<Axes<CommandMsg>>,
    horizon: Sender<Axes<HorizonMsg>>,
    params: Receiver<ParamsMsg>,
    setpoint: Receiver<SetpointMsg>,
    reference: Receiver<Axes<ReferenceMsg>>,
    ack: Sender<AckMsg>,
    stream: Sender<StreamMsg>,
    /// References refused for an axis the stack does not have (counted for the log).
    unknown_axis_refused: u64,
}

impl Ports {
    /// The predictions of cycle `seq`: realtime, until `give_up_ns`; lockstep,
    /// until they come or a stop is requested.
    fn prediction(
        &mut self,
        seq: u64,
        clock: ClockMode,
        give_up_ns: u64,
        setup: &Setup,
    ) -> anyhow::Result<Option<Axes<PredictionMsg>>> {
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

    /// Apply and answer the pending requests, each on the axes it names;
    /// they take effect in cycle `seq`.
    fn requests(&mut self, stages: &mut [ControllerStage], seq: u64) -> anyhow::Result<()> {
        while let Some(p) = self.params.try_next()? {
            answer_on_axes(stages, p.axis, |stage| stage.on_params(&p, seq, now_ns()), |a| self.send_answer(a))?;
        }
        while let Some(s) = self.setpoint.try_next()? {
            answer_on_axes(stages, s.axis, |stage| stage.on_setpoint(&s, seq, now_ns()), |a| self.send_answer(a))?;
        }
        while let Some(refs) = self.reference.try_next()? {
            for (i, r) in refs.as_slice().iter().enumerate().filter(|(_, r)| r.mode != ReferenceMode::None as u32) {
                let now = now_ns();
                let result = match stages.get_mut(i) {
                    Some(stage) => stage.on_reference(r, now).map_err(|e| (e.to_string(), stage.stream().counts().1)),
                    None => {
                        self.unknown_axis_refused += 1;
                        Err((format!("axis {i}: the stack has {} axes", stages.len()), self.unknown_axis_refused))
                    }
                };
                // Only a refusal is answered (an accepted reference shows in
                // the command); the log says the 1st, 10th, 100th, ... (an
                // application that streams refused references does not flood it).
                if let Err((reason, refused)) = result {
                    if is_power_of_ten(refused) {
                        tracing::warn!("reference {} refused ({refused} so far): {reason}", r.seq);
                    }
                    let mut ack = AckMsg::answer(Role::Controller, r.seq, seq, now, Err(reason));
                    ack.axis = i as u32;
                    self.ack.send(ack)?;
                }
            }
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

/// 1, 10, 100, ...
fn is_power_of_ten(n: u64) -> bool {
    let mut p: u64 = 1;
    while p < n {
        match p.checked_mul(10) {
            Some(q) => p = q,
            None => return false,
        }
    }
    p == n
}

/// Run until stopped, every axis of the robot in the same cycles.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    // Built before subscribing: states published meanwhile would queue up.
    let mut stages: Vec<ControllerStage> =
        setup.robot.axes.iter().map(|a| ControllerStage::new(&a.config)).collect::<Result<_, _>>()?;
    let n = stages.len();
    let stack = Stack::join(prefix, Role::Controller.name())?;
    let mut ports = Ports {
        state: stack.receiver(STAGE_BUFFER)?,
        predictions: BySeq::new(stack.receiver(STAGE_BUFFER)?),
        command: stack.sender()?,
        horizon: stack.sender()?,
        params: stack.receiver(4)?,
        setpoint: stack.receiver(4)?,
        reference: stack.receiver(STAGE_BUFFER)?,
        ack: stack.sender()?,
        stream: stack.sender()?,
        unknown_axis_refused: 0,
    };
    let period_ns = setup.config.timing.period_ns();
    let mut status = StatusReporter::new(&stack, Role::Controller, period_ns)?;
    status.ready()?;
    let prediction_wait_ns = ((setup.config.stack.prediction_wait_us * 1e3) as u64).min(period_ns);
    let wait = setup.config.stack.controller_wait;
    let mut horizons = Axes::<HorizonMsg>::new(n);
    let mut commands = Axes::<CommandMsg>::new(n);
    let mut next_due: Option<u64> = None;
    let mut last: Option<(u64, u64)> = None;
    // What drives each axis: sent every STREAM_STATUS_NS and when its owner changes.
    let mut stream_sent: Vec<(u64, Option<Text>)> = vec![(0, None); n];
    while !setup.stop.requested() {
        let Some(states) = next_message(&ports.state, next_due, clock, wait, period_ns, setup)? else {
            continue;
        };
        let state = states.axes[0];
        status.late(input_lateness(last, state.seq, state.t_ns, now_ns(), period_ns, 0));
        last = Some((state.seq, state.t_ns));
        next_due = Some(state.due_ns + period_ns);
        let predictions = ports.prediction(state.seq, clock, state.t_ns + prediction_wait_ns, setup)?;
        ports.requests(&mut stages, state.seq)?;
        commands.count = states.count.min(n as u32);
        let mut no_estimate = false;
        for (i, (stage, s)) in stages.iter_mut().zip(states.as_slice()).enumerate() {
            let prediction = predictions.as_ref().and_then(|p| p.get(i));
            commands.axes[i] = stage.on_inputs(s, prediction, now_ns());
            no_estimate |= commands.axes[i].flags & COMMAND_FLAG_NO_ESTIMATE != 0;
        }
        ports.command.send(commands)?;
        let t_command = now_ns();
        // Off the critical path: the horizons (drive-io needs them from the next cycle on).
        horizons.count = commands.count;
        for (i, stage) in stages.iter_mut().enumerate().take(commands.count as usize) {
            stage.horizon(state.seq, now_ns(), &mut horizons.axes[i]);
            if let Some(episode) = stage.take_episode() {
                tracing::warn!(axis = %setup.robot.axes[i].name, "ran degraded {episode}");
            }
            if let Some((app, silent_ns)) = stage.stream().take_silence() {
                let action = setup.robot.axes[i].config.reference.on_silence;
                let ms = silent_ns as f64 / 1e6;
                tracing::warn!(axis = %setup.robot.axes[i].name, "application `{app}` silent for {ms:.0} ms: {}", action.doing());
            }
        }
        ports.horizon.send(horizons)?;
        let now = now_ns();
        for (i, stage) in stages.iter_mut().enumerate() {
            let owner = stage.stream().owner();
            let (at, was) = &mut stream_sent[i];
            if now >= *at + STREAM_STATUS_NS || *was != owner {
                ports.stream.send(stage.stream().status(i as u32, now))?;
                *at = now;
                *was = owner;
            }
        }
        if no_estimate {
            status.miss();
        }
        status.cycle(t_command.saturating_sub(state.t_ns));
        status.maybe_publish(now_ns(), false)?;
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::is_power_of_ten;

    #[test]
    fn refusals_are_logged_at_one_ten_a_hundred_and_so_on() {
        let logged: Vec<u64> = (0..2000).filter(|&n| is_power_of_ten(n)).collect();
        assert_eq!(logged, [1, 10, 100, 1000]);
        assert!(!is_power_of_ten(u64::MAX));
    }
}
