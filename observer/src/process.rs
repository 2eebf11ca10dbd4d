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
//! A robot (`[[axis]]`): one observer per axis, all in the same cycle: the
//! states of every axis come in one message, the predictions go out in one;
//! a request names its axis or all, and each axis answers it.

use sea_core::config::WaitMode;
use sea_core::msg::{answer_on_axes, AckMsg, Axes, CommandMsg, ParamsMsg, PredictionMsg, Role, StateMsg};
use sea_ipc::clock::now_ns;
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Stack, STAGE_BUFFER};
use sea_ipc::status::{input_lateness, StatusReporter};
use sea_ipc::wait::{first_fresh, BySeq, FALLBACK_WAIT_MS};

use crate::stage::ObserverStage;

/// Lockstep: how often to look at the stop flag while waiting for the command, ms.
const LOCKSTEP_WAIT_MS: u64 = 50;

/// Run until stopped, every axis of the robot in the same cycles.
pub fn run(setup: &Setup, prefix: &str, clock: ClockMode) -> anyhow::Result<()> {
    // Built before subscribing: states published meanwhile would queue up.
    let mut stages: Vec<ObserverStage> =
        setup.robot.axes.iter().map(|a| ObserverStage::new(&a.config)).collect::<Result<_, _>>()?;
    let n = stages.len();
    let stack = Stack::join(prefix, Role::Observer.name())?;
    let state_rx = stack.receiver::<Axes<StateMsg>>(STAGE_BUFFER)?;
    let mut commands = BySeq::new(stack.receiver::<Axes<CommandMsg>>(STAGE_BUFFER)?);
    let params_rx = stack.receiver::<ParamsMsg>(4)?;
    let prediction_tx = stack.sender::<Axes<PredictionMsg>>()?;
    let ack_tx = stack.sender::<AckMsg>()?;
    let period_ns = setup.config.timing.period_ns();
    let mut status = StatusReporter::new(&stack, Role::Observer, period_ns)?;
    status.ready()?;
    let wait_for_command = match clock {
        ClockMode::Lockstep => Some(LOCKSTEP_WAIT_MS),
        ClockMode::Realtime if setup.config.stack.controller_wait == WaitMode::Event => Some(FALLBACK_WAIT_MS),
        ClockMode::Realtime => None,
    };
    let mut previous: Option<(u64, u64)> = None;
    // The predictions last published (of the current cycle): a seed of some
    // axes goes out with the others' predictions of that cycle.
    let mut published = Axes::<PredictionMsg>::new(n);
    while !setup.stop.requested() {
        // The first state taken is the first fresh one (see `first_fresh`).
        let states = if previous.is_some() { state_rx.try_next()? } else { first_fresh(&state_rx, period_ns)? };
        let Some(states) = states else {
            state_rx.wait(std::time::Duration::from_millis(FALLBACK_WAIT_MS))?;
            continue;
        };
        let (seq, t_ns) = (states.axes[0].seq, states.axes[0].t_ns);
        let now = now_ns();
        // Its deadline: the next state, when the prediction is needed.
        status.late(input_lateness(previous, seq, t_ns, now, period_ns, period_ns));
        previous = Some((seq, t_ns));
        let mut seeded = false;
        for (i, (stage, state)) in stages.iter_mut().zip(states.as_slice()).enumerate() {
            if let Some(seed) = stage.on_state(state, now) {
                published.axes[i] = seed;
                seeded = true;
            } else if published.axes[i].seq != seq {
                // Nothing of this cycle published for it: not an estimate.
                published.axes[i] = PredictionMsg { seq, t_ns: now, ..Default::default() };
            }
        }
        if seeded {
            prediction_tx.send(published)?;
        }
        while let Some(p) = params_rx.try_next()? {
            answer_on_axes(
                &mut stages,
                p.axis,
                |stage| stage.on_params(&p, seq, now_ns()),
                |ack| {
                    if ack.accepted == 0 {
                        tracing::warn!("parameter request {} refused: {}", p.request_id, ack.text.as_string());
                    }
                    ack_tx.send(ack)
                },
            )?;
        }
        let mut command = commands.take(seq)?;
        if let Some(ms) = wait_for_command {
            let lockstep = clock == ClockMode::Lockstep;
            while command.is_none() && !setup.stop.requested() {
                commands.receiver().wait(std::time::Duration::from_millis(ms))?;
                command = commands.take(seq)?;
                if !lockstep {
                    break;
                }
            }
        }
        if command.is_none() {
            status.miss();
        }
        let mut out = Axes::<PredictionMsg>::new(n);
        let mut any = false;
        for (i, stage) in stages.iter_mut().enumerate() {
            let c = command.as_ref().and_then(|c| c.get(i));
            out.axes[i] = match stage.predict(c, now_ns()) {
                Some(p) => {
                    any = true;
                    p
                }
                None => PredictionMsg { seq: seq + 1, t_ns: now_ns(), ..Default::default() },
            };
        }
        if any {
            prediction_tx.send(out)?;
            published = out;
            status.cycle(out.axes[0].t_ns.saturating_sub(t_ns));
        }
        status.maybe_publish(now_ns(), false)?;
    }
    status.maybe_publish(now_ns(), true)?;
    Ok(())
}
