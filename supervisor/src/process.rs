//! The supervisor process loop: check every message as it arrives, answer
//! each state with the heartbeat of its cycle (a lease of
//! `supervisor.lease_cycles`), keep the heartbeat going when drive-io falls
//! silent, and log trips, their explanations and stalls that stayed within
//! their budget. (The resources of dead nodes are cleaned up by `sea up`
//! when a process exits, and by every node a restarted process creates:
//! listing the nodes takes a millisecond and now and then hundreds, which
//! must not happen on this cycle.)
//!
//! Realtime: time-triggered. It is not on the state-to-command path
//! (drive-io runs on the lease), so it sleeps on absolute deadlines to a
//! quarter period after each state is due and looks then; while drive-io is
//! silent it looks every half period (an iceoryx2 event wait cannot time out
//! in under a few ms here).
//! Lockstep: it blocks on the state event; silence is not judged (no wall clock).
//!
//! A robot (`[[axis]]`): one set of rules per axis on its axis's topics, each
//! with its own heartbeat; status and operator requests are the robot's. A
//! dead or hung process is stale on every axis, so every axis trips; a limit
//! trip stops its axis alone with `supervisor.trip_scope = "axis"`, every
//! axis with `"all"` ([`Trip::OtherAxis`]). The operator's answer is the
//! robot's (the first refusal, naming its axis).

use sea_core::config::TripScope;
use sea_core::msg::{
    CommandMsg, OperatorMsg, PredictionMsg, Role, SafetyMsg, StateMsg, StatusMsg, Text, OPERATOR_REFUSED,
};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Sender, Stack, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;

use crate::stage::SupervisorStage;
use crate::Trip;

/// One axis: its rules and its topics.
struct Axis {
    /// The axis's name, for the whole run (a trip of another axis names it).
    name: &'static str,
    stage: SupervisorStage,
    state: Receiver<StateMsg>,
    prediction: Receiver<PredictionMsg>,
    command: Receiver<CommandMsg>,
    safety: Sender<SafetyMsg>,
    last_state_at: Option<u64>,
    silent_published: u64,
    latched: Option<(u32, Text)>,
    /// This round's heartbeat, until sent.
    beat: Option<SafetyMsg>,
}

impl Axis {
    /// This axis's heartbeat of this round, if one is due: on a state, or
    /// when drive-io has been silent one more cycle (by the wall clock).
    /// Returns the latency to the state's sample instant, ns, if a state came.
    fn decide(&mut self, clock: ClockMode, period_ns: u64) -> anyhow::Result<Option<u64>> {
        while let Some(p) = self.prediction.try_next()? {
            self.stage.on_prediction(&p);
        }
        while let Some(c) = self.command.try_next()? {
            self.stage.on_command(&c);
        }
        // The clock first, then the queue: silence is judged only at an instant
        // after which no state was waiting (being descheduled in between then
        // only shortens the silence measured, never invents one).
        let looked = now_ns();
        let mut latency = None;
        self.beat = if let Some(state) = self.state.try_next()? {
            let now = now_ns();
            self.last_state_at = Some(state.t_ns);
            self.silent_published = 0;
            latency = Some(now.saturating_sub(state.t_ns));
            Some(self.stage.on_state(&state, now))
        } else {
            // Lockstep has no wall clock: drive-io waits as long as the others take.
            let silent = match (clock, self.last_state_at) {
                (ClockMode::Realtime, Some(t)) => looked.saturating_sub(t) / period_ns,
                _ => 0,
            };
            (silent > self.silent_published).then(|| {
                self.silent_published = silent;
                self.stage.on_silence(silent, looked)
            })
        };
        Ok(latency)
    }
}

/// Run until stopped, every axis of the robot with its own rules; a trip of
/// one axis stops every axis with `supervisor.trip_scope = "all"`.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::Supervisor.name())?;
    let robot = &setup.robot;
    let mut axes = Vec::with_capacity(robot.axes.len());
    for (i, a) in robot.axes.iter().enumerate() {
        axes.push(Axis {
            // Leaked once per axis at start: trips are plain values that name it.
            name: Box::leak(a.name.clone().into_boxed_str()),
            stage: if robot.declared {
                SupervisorStage::for_axis(&a.config, &a.name)
            } else {
                SupervisorStage::new(&a.config)
            },
            state: stack.receiver_at(i, STAGE_BUFFER)?,
            prediction: stack.receiver_at(i, STAGE_BUFFER)?,
            command: stack.receiver_at(i, STAGE_BUFFER)?,
            safety: stack.sender_at(i)?,
            last_state_at: None,
            silent_published: 0,
            latched: None,
            beat: None,
        });
    }
    let operator: Receiver<OperatorMsg> = stack.receiver(16)?;
    let status_rx: Receiver<StatusMsg> = stack.receiver(64)?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut status = StatusReporter::new(&stack, Role::Supervisor, period_ns)?;
    status.ready()?;
    let scope = setup.config.supervisor.trip_scope;
    let mut answered = 0;
    while !setup.stop.requested() {
        while let Some(s) = status_rx.try_next()? {
            axes.iter_mut().for_each(|a| a.stage.on_status(&s));
        }
        while let Some(o) = operator.try_next()? {
            axes.iter_mut().for_each(|a| a.stage.on_operator(&o));
        }
        let mut latency = None;
        for a in &mut axes {
            latency = latency.max(a.decide(clock, period_ns)?);
        }
        if let Some(l) = latency {
            status.cycle(l);
        }
        if axes.iter().any(|a| a.beat.is_some()) {
            let mut stall_logged = false;
            if scope == TripScope::All {
                spread_trip(&mut axes);
            }
            robot_answer(&mut axes, &mut answered);
            for a in &mut axes {
                let Some(h) = a.beat.take() else { continue };
                a.safety.send(h)?;
                log_transition(&mut a.latched, &h, a.name);
                // A process's stall is the same on every axis: said once.
                if let Some(stall) = a.stage.take_stall().filter(|_| !stall_logged) {
                    stall_logged = true;
                    tracing::warn!(seq = h.seq, "stall within its budget: {stall}");
                }
            }
            continue;
        }
        let now = now_ns();
        status.maybe_publish(now, false)?;
        match (clock, axes[0].last_state_at) {
            (ClockMode::Realtime, Some(t)) => {
                let due = t + period_ns + period_ns / 4;
                let wake = if due > now { due } else { now + period_ns / 2 };
                sleep_until(wake);
                status.late(now_ns().saturating_sub(wake));
            }
            _ => axes[0].state.wait(std::time::Duration::from_millis(1))?,
        }
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

/// `trip_scope = "all"`: the first axis tripped on its own puts every other
/// axis with a heartbeat this round in the safe state too (latched: a reset
/// clears it once that axis's own condition is clear).
fn spread_trip(axes: &mut [Axis]) {
    let own = |a: &Axis| a.stage.trip().is_some_and(|(_, t)| !matches!(t, Trip::OtherAxis { .. }));
    let Some(first) = axes.iter().position(own) else { return };
    let name = axes[first].name;
    for (i, a) in axes.iter_mut().enumerate() {
        if i == first || a.stage.trip().is_some() {
            continue;
        }
        if let Some(h) = a.beat {
            a.beat = Some(a.stage.trip_with(Trip::OtherAxis { axis: name }, &h));
        }
    }
}

/// The operator's answer is the robot's: once every axis has answered the
/// newest request, every heartbeat carries the first refusal (which names its
/// axis) or, if none refused, the first axis's answer.
/// The text of the answer goes with the round that first gives it
/// (`answered`: the request last answered); later heartbeats keep their own.
fn robot_answer(axes: &mut [Axis], answered: &mut u64) {
    if axes.len() < 2 {
        return;
    }
    let answers = || axes.iter().filter_map(|a| a.beat);
    let Some(first) = answers().next() else { return };
    if answers().any(|h| h.operator_request_id != first.operator_request_id) {
        return;
    }
    let chosen = answers().find(|h| h.operator_result == OPERATOR_REFUSED).unwrap_or(first);
    let fresh = chosen.operator_request_id != *answered;
    *answered = chosen.operator_request_id;
    for a in axes.iter_mut() {
        if let Some(h) = a.beat.as_mut() {
            h.operator_result = chosen.operator_result;
            if fresh {
                h.text = chosen.text;
            }
        }
    }
}

/// Log a trip when it latches, again when its text changes (a silent
/// process came back and said how late it woke), and when it clears.
fn log_transition(latched: &mut Option<(u32, Text)>, h: &SafetyMsg, axis: &str) {
    let now = (h.enable == 0).then_some((h.trip_code, h.text));
    if now != *latched {
        match (now, *latched) {
            (Some((code, _)), Some((was, _))) if code == was => {
                tracing::warn!(seq = h.seq, code, axis, "trip explained: {}", h.text.as_string())
            }
            (Some((code, _)), _) => tracing::warn!(seq = h.seq, code, axis, "trip: {}", h.text.as_string()),
            (None, _) => tracing::warn!(seq = h.seq, axis, "trip cleared: {}", h.text.as_string()),
        }
        *latched = now;
    }
}
