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

use sea_core::msg::{CommandMsg, OperatorMsg, PredictionMsg, Role, SafetyMsg, StateMsg, StatusMsg};
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Sender, Stack, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;

use crate::stage::SupervisorStage;

struct Ports {
    state: Receiver<StateMsg>,
    prediction: Receiver<PredictionMsg>,
    command: Receiver<CommandMsg>,
    operator: Receiver<OperatorMsg>,
    status: Receiver<StatusMsg>,
    safety: Sender<SafetyMsg>,
}

impl Ports {
    fn drain_side_inputs(&self, stage: &mut SupervisorStage) -> anyhow::Result<()> {
        while let Some(p) = self.prediction.try_next()? {
            stage.on_prediction(&p);
        }
        while let Some(s) = self.status.try_next()? {
            stage.on_status(&s);
        }
        while let Some(c) = self.command.try_next()? {
            stage.on_command(&c);
        }
        while let Some(o) = self.operator.try_next()? {
            stage.on_operator(&o);
        }
        Ok(())
    }
}

/// Run until stopped.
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
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let mut status = StatusReporter::new(&stack, Role::Supervisor, period_ns)?;
    status.ready()?;
    let mut stage = SupervisorStage::new(&setup.config);

    let mut last_state_at: Option<u64> = None;
    let mut silent_published = 0;
    let mut latched = None;
    while !setup.stop.requested() {
        ports.drain_side_inputs(&mut stage)?;
        // The clock first, then the queue: silence is judged only at an instant
        // after which no state was waiting (being descheduled in between then
        // only shortens the silence measured, never invents one).
        let looked = now_ns();
        let heartbeat = if let Some(state) = ports.state.try_next()? {
            let now = now_ns();
            last_state_at = Some(state.t_ns);
            silent_published = 0;
            status.cycle(now.saturating_sub(state.t_ns));
            Some(stage.on_state(&state, now))
        } else {
            let now = looked;
            // Lockstep has no wall clock: drive-io waits as long as the others take.
            let silent = match (clock, last_state_at) {
                (ClockMode::Realtime, Some(t)) => now.saturating_sub(t) / period_ns,
                _ => 0,
            };
            (silent > silent_published).then(|| {
                silent_published = silent;
                stage.on_silence(silent, now)
            })
        };
        if let Some(h) = heartbeat {
            ports.safety.send(h)?;
            log_transition(&mut latched, &h);
            if let Some(stall) = stage.take_stall() {
                tracing::warn!(seq = h.seq, "stall within its budget: {stall}");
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

/// Log a trip when it latches, again when its text changes (a silent
/// process came back and said how late it woke), and when it clears.
fn log_transition(latched: &mut Option<(u32, sea_core::msg::Text)>, h: &SafetyMsg) {
    let now = (h.enable == 0).then_some((h.trip_code, h.text));
    if now != *latched {
        match (now, *latched) {
            (Some((code, _)), Some((was, _))) if code == was => {
                tracing::warn!(seq = h.seq, code, "trip explained: {}", h.text.as_string())
            }
            (Some((code, _)), _) => tracing::warn!(seq = h.seq, code, "trip: {}", h.text.as_string()),
            (None, _) => tracing::warn!(seq = h.seq, "trip cleared: {}", h.text.as_string()),
        }
        *latched = now;
    }
}
