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

use sea_core::config::{Arm, TripScope};
use sea_core::msg::{
    Axes, CommandMsg, OperatorMsg, PredictionMsg, Role, SafetyMsg, StateMsg, StatusMsg, Text, OPERATOR_REFUSED,
    SAFETY_FLAG_ARMING, SAFETY_FLAG_EXPLAINED,
};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Sender, Stack, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;

use crate::stage::SupervisorStage;
use crate::Trip;

struct Ports {
    state: Receiver<Axes<StateMsg>>,
    prediction: Receiver<Axes<PredictionMsg>>,
    command: Receiver<Axes<CommandMsg>>,
    operator: Receiver<OperatorMsg>,
    status: Receiver<StatusMsg>,
    safety: Sender<Axes<SafetyMsg>>,
}

/// One axis: its rules.
struct Axis {
    /// The axis's name, for the whole run (a trip of another axis names it).
    name: &'static str,
    stage: SupervisorStage,
    latched: Option<(u32, Text)>,
    /// The arming text last logged (None: armed, or nothing said yet).
    arming: Option<Text>,
}

/// A realtime stack arms (torque once every role has kept its deadlines);
/// lockstep has no deadline to miss and arms only to wait for a reset
/// (`supervisor.arm = "on_reset"`).
fn arming(stage: SupervisorStage, clock: ClockMode, arm: Arm) -> SupervisorStage {
    if clock == ClockMode::Realtime || arm == Arm::OnReset {
        stage.arming()
    } else {
        stage
    }
}

impl Ports {
    fn drain_side_inputs(&self, axes: &mut [Axis]) -> anyhow::Result<()> {
        while let Some(p) = self.prediction.try_next()? {
            axes.iter_mut().zip(p.as_slice()).for_each(|(a, p)| a.stage.on_prediction(p));
        }
        while let Some(s) = self.status.try_next()? {
            axes.iter_mut().for_each(|a| a.stage.on_status(&s));
        }
        while let Some(c) = self.command.try_next()? {
            axes.iter_mut().zip(c.as_slice()).for_each(|(a, c)| a.stage.on_command(c));
        }
        while let Some(o) = self.operator.try_next()? {
            axes.iter_mut().for_each(|a| a.stage.on_operator(&o));
        }
        Ok(())
    }
}

/// Run until stopped, every axis of the robot with its own rules; a trip of
/// one axis stops every axis with `supervisor.trip_scope = "all"`.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    let stack = Stack::join(prefix, Role::Supervisor.name())?;
    let ports = Ports {
        state: stack.receiver(STAGE_BUFFER)?,
        prediction: stack.receiver(STAGE_BUFFER)?,
        command: stack.receiver(STAGE_BUFFER)?,
        operator: stack.receiver(16)?,
        status: stack.receiver(64)?,
        safety: stack.sender()?,
    };
    let period_ns = setup.config.timing.period_ns();
    let mut status = StatusReporter::new(&stack, Role::Supervisor, period_ns)?;
    status.ready()?;
    let robot = &setup.robot;
    let mut axes: Vec<Axis> = robot
        .axes
        .iter()
        .map(|a| Axis {
            name: crate::axis_label(&a.name),
            stage: arming(
                if robot.declared {
                    SupervisorStage::for_axis(&a.config, &a.name)
                } else {
                    SupervisorStage::new(&a.config)
                },
                clock,
                a.config.supervisor.arm,
            ),
            latched: None,
            arming: None,
        })
        .collect();
    let scope = setup.config.supervisor.trip_scope;
    let mut beats = Axes::<SafetyMsg>::new(axes.len());
    let mut answered = 0;
    let mut last_state_at: Option<u64> = None;
    let mut silent_published = 0;
    while !setup.stop.requested() {
        // The clock first, then the queue: silence is judged only at an instant
        // after which no state was waiting (being descheduled in between then
        // only shortens the silence measured, never invents one).
        let looked = now_ns();
        let state = ports.state.try_next()?;
        // The side inputs after the state: whatever was sent before it is in
        // (a command of the last cycle that came while the state was taken).
        ports.drain_side_inputs(&mut axes)?;
        let decided = if let Some(states) = state {
            let now = now_ns();
            last_state_at = Some(states.axes[0].t_ns);
            silent_published = 0;
            status.cycle(now.saturating_sub(states.axes[0].t_ns));
            for ((a, s), h) in axes.iter_mut().zip(states.as_slice()).zip(beats.axes.iter_mut()) {
                *h = a.stage.on_state(s, now);
            }
            true
        } else {
            // Lockstep has no wall clock: drive-io waits as long as the others take.
            let silent = match (clock, last_state_at) {
                (ClockMode::Realtime, Some(t)) => looked.saturating_sub(t) / period_ns,
                _ => 0,
            };
            let due = silent > silent_published;
            if due {
                silent_published = silent;
                for (a, h) in axes.iter_mut().zip(beats.axes.iter_mut()) {
                    *h = a.stage.on_silence(silent, looked);
                }
            }
            due
        };
        if decided {
            if scope == TripScope::All {
                spread_trip(&mut axes, &mut beats);
            }
            robot_answer(&mut beats, &mut answered);
            ports.safety.send(beats)?;
            let mut stall_logged = false;
            for (a, h) in axes.iter_mut().zip(beats.as_slice()) {
                log_transition(&mut a.latched, h, a.name);
                log_arming(&mut a.arming, h, a.name);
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
        match (clock, last_state_at) {
            (ClockMode::Realtime, Some(t)) => {
                let due = t + period_ns + period_ns / 4;
                let wake = if due > now { due } else { now + period_ns / 2 };
                sleep_until(wake);
                status.late(now_ns().saturating_sub(wake));
            }
            _ => ports.state.wait(std::time::Duration::from_millis(1))?,
        }
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}

/// `trip_scope = "all"`: the first axis tripped on its own puts every other
/// axis with a heartbeat this round in the safe state too (latched: a reset
/// clears it once that axis's own condition is clear).
fn spread_trip(axes: &mut [Axis], beats: &mut Axes<SafetyMsg>) {
    let Some(first) = axes.iter().position(|a| a.stage.tripped_on_its_own()) else { return };
    let name = axes[first].name;
    for (i, (a, h)) in axes.iter_mut().zip(beats.axes.iter_mut()).enumerate() {
        if i != first && a.stage.trip().is_none() {
            *h = a.stage.trip_with(Trip::OtherAxis { axis: name }, h);
        }
    }
}

/// The operator's answer is the robot's: once every axis has answered the
/// newest request, every heartbeat carries the first refusal (which names its
/// axis) or, if none refused, the first axis's answer.
/// The text of the answer goes with the round that first gives it
/// (`answered`: the request last answered); later heartbeats keep their own.
fn robot_answer(beats: &mut Axes<SafetyMsg>, answered: &mut u64) {
    let all = beats.as_slice();
    if all.len() < 2 || all.iter().any(|h| h.operator_request_id != all[0].operator_request_id) {
        return;
    }
    let chosen = *all.iter().find(|h| h.operator_result == OPERATOR_REFUSED).unwrap_or(&all[0]);
    let fresh = chosen.operator_request_id != *answered;
    *answered = chosen.operator_request_id;
    for h in beats.as_mut_slice() {
        h.operator_result = chosen.operator_result;
        if fresh {
            h.text = chosen.text;
        }
    }
}

/// Log what holds arming back each time it changes, and the arming itself.
fn log_arming(said: &mut Option<Text>, h: &SafetyMsg, axis: &str) {
    let arming = h.flags & SAFETY_FLAG_ARMING != 0;
    match (arming, *said) {
        (true, s) if s != Some(h.text) => {
            tracing::info!(seq = h.seq, axis, "{}", h.text.as_string());
            *said = Some(h.text);
        }
        (false, Some(_)) if h.enable == 1 => {
            tracing::info!(seq = h.seq, axis, "armed: torque enabled at cycle {}", h.seq);
            *said = None;
        }
        _ => {}
    }
}

/// Log a trip when it latches, again when its text changes (a silent
/// process came back and said how late it woke), and when it clears.
fn log_transition(latched: &mut Option<(u32, Text)>, h: &SafetyMsg, axis: &str) {
    let now = (h.enable == 0 && h.trip_code != 0).then_some((h.trip_code, h.text));
    if now != *latched {
        match (now, *latched) {
            (Some((code, _)), Some((was, _))) if code == was => {
                let explained = h.flags & SAFETY_FLAG_EXPLAINED != 0;
                let how = if explained { "explained" } else { "not explained" };
                tracing::warn!(seq = h.seq, code, axis, "trip text settled ({how}): {}", h.text.as_string())
            }
            (Some((code, _)), _) => tracing::warn!(seq = h.seq, code, axis, "trip: {}", h.text.as_string()),
            (None, _) => tracing::warn!(seq = h.seq, axis, "trip cleared: {}", h.text.as_string()),
        }
        *latched = now;
    }
}
