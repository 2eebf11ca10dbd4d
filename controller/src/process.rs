//! The controller process loop: wake on each estimate, compute the command
//! of the same cycle from the matching state, publish it.
//!
//! Realtime: it waits for the estimate as `[stack] controller_wait` says. If
//! none comes while a state is more than a period old, the observer is lost:
//! the controller then runs on the states alone (the estimate fades out, the
//! commands are flagged) until estimates come again. Lockstep: it always
//! waits for the estimate.
//!
//! Parameter and setpoint requests are applied between cycles and answered
//! on the ack topic (refused requests change nothing).

use sea_core::config::WaitMode;
use sea_core::msg::{AckMsg, CommandMsg, EstimateMsg, ParamsMsg, Role, SetpointMsg, StateMsg};
use sea_ipc::clock::now_ns;
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Receiver, Sender, Stack, Topic, STAGE_BUFFER};
use sea_ipc::status::StatusReporter;
use sea_ipc::wait::next_message;

use crate::stage::ControllerStage;

/// How long to wait for the state of an estimate's cycle to arrive, ns.
const STATE_GRACE_NS: u64 = 2_000_000;

struct Ports {
    state: Receiver<StateMsg>,
    estimate: Receiver<EstimateMsg>,
    command: Sender<CommandMsg>,
    params: Receiver<ParamsMsg>,
    setpoint: Receiver<SetpointMsg>,
    ack: Sender<AckMsg>,
}

impl Ports {
    /// The state of `seq`, waiting a bounded moment: it was published before
    /// the estimate, but drive-io fills its subscribers' queues one after the
    /// other and may be preempted in between.
    fn state_of(&self, seq: u64, newest: &mut Option<StateMsg>) -> anyhow::Result<Option<StateMsg>> {
        let give_up = now_ns() + STATE_GRACE_NS;
        loop {
            while let Some(s) = self.state.try_next()? {
                *newest = Some(s);
                if s.seq >= seq {
                    break;
                }
            }
            if newest.is_some_and(|s| s.seq >= seq) || now_ns() >= give_up {
                return Ok(newest.filter(|s| s.seq == seq));
            }
            std::hint::spin_loop();
        }
    }

    /// The newest state received (draining the queue).
    fn newest_state(&self, newest: &mut Option<StateMsg>) -> anyhow::Result<Option<StateMsg>> {
        if let Some(s) = self.state.latest()? {
            *newest = Some(s);
        }
        Ok(*newest)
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
        self.ack.send(ack)?;
        Ok(())
    }
}

/// Run until stopped.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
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
    let mut stage = ControllerStage::new(&setup.config)?;
    let period_ns = (setup.config.timing.sample_period_s * 1e9).round() as u64;
    let wait = setup.config.stack.controller_wait;
    let mut newest: Option<StateMsg> = None;
    let mut last: Option<StateMsg> = None;
    let mut observer_lost = false;
    while !setup.stop.requested() {
        let last_t_ns = last.map(|s| s.t_ns);
        let (state, estimate) = if !observer_lost {
            match next_message(&ports.estimate, last_t_ns, clock, wait, period_ns, setup)? {
                Some(e) => match ports.state_of(e.seq, &mut newest)? {
                    Some(s) => (s, Some(e)),
                    None => {
                        status.miss();
                        continue;
                    }
                },
                None => {
                    // Nothing came: a state without its estimate for over a period means the observer is lost.
                    let unanswered = ports
                        .newest_state(&mut newest)?
                        .filter(|s| last.is_none_or(|l| s.seq > l.seq))
                        .filter(|s| now_ns().saturating_sub(s.t_ns) > period_ns);
                    match unanswered {
                        Some(s) if clock == ClockMode::Realtime => {
                            tracing::warn!(seq = s.seq, "observer lost: continuing without disturbance estimates");
                            observer_lost = true;
                            (s, None)
                        }
                        _ => continue,
                    }
                }
            }
        } else {
            let Some(mut s) = next_message(&ports.state, last_t_ns, clock, WaitMode::Event, period_ns, setup)? else {
                continue;
            };
            // Skip a backlog: only the newest state is worth a command.
            while let Some(n) = ports.state.try_next()? {
                s = n;
            }
            newest = Some(s);
            let e = ports.estimate.latest()?;
            if e.is_some_and(|e| e.seq + 1 >= s.seq) {
                tracing::warn!(seq = s.seq, "observer back: disturbance estimates again");
                observer_lost = false;
            }
            (s, e.filter(|e| e.seq == s.seq))
        };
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
