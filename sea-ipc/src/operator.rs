//! An operator's connection to a running stack: e-stop and reset requests
//! to the supervisor, parameter and setpoint requests to observer and
//! controller, each answered within a bounded wait (or, for the dashboard,
//! sent without waiting and matched to the answers as they come). Used by
//! `sea estop`, `sea reset`, `sea param`, the dashboard, the fault tests and
//! benchmarks.

use std::time::{Duration, Instant};

use crate::clock::now_ns;
use crate::services::{Receiver, Sender, Stack};
use anyhow::bail;
use sea_core::msg::{
    AckMsg, Axes, OperatorAction, OperatorMsg, ParamsMsg, Role, SafetyMsg, SetpointMsg, StateMsg, StatusMsg, AXIS_ALL,
    OPERATOR_REFUSED,
};

/// How an answered request ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer<T> {
    /// Done; the message that says so.
    Done(T),
    /// Refused, with the reason.
    Refused(String),
}

/// Call `f` until it gives Some, every millisecond, for at most `timeout`
/// (at least once); None if it never did.
pub fn poll<T>(timeout: Duration, mut f: impl FnMut() -> anyhow::Result<Option<T>>) -> anyhow::Result<Option<T>> {
    let end = Instant::now() + timeout;
    loop {
        if let Some(v) = f()? {
            return Ok(Some(v));
        }
        if Instant::now() >= end {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A connection to stack `prefix` as an operator.
pub struct Operator {
    _stack: Stack,
    operator: Sender<OperatorMsg>,
    params: Sender<ParamsMsg>,
    setpoint: Sender<SetpointMsg>,
    safety: Receiver<Axes<SafetyMsg>>,
    ack: Receiver<AckMsg>,
    state: Receiver<Axes<StateMsg>>,
    status: Receiver<StatusMsg>,
    statuses: Vec<StatusMsg>,
    last_id: u64,
}

impl Operator {
    /// Join stack `prefix` as node `name`.
    pub fn connect(prefix: &str, name: &str) -> anyhow::Result<Self> {
        let stack = Stack::join(prefix, name)?;
        Ok(Self {
            operator: stack.sender()?,
            params: stack.sender()?,
            setpoint: stack.sender()?,
            safety: stack.receiver(64)?,
            ack: stack.receiver(64)?,
            state: stack.receiver(1)?,
            status: stack.receiver(64)?,
            statuses: Vec::new(),
            _stack: stack,
            last_id: 0,
        })
    }

    /// A fresh request id: increasing and, being a monotonic time, unique across senders.
    fn next_id(&mut self) -> u64 {
        self.last_id = now_ns().max(self.last_id + 1);
        self.last_id
    }

    /// The newest heartbeat of the first axis (it carries the robot's operator answer), waiting up to `timeout` for one.
    pub fn safety(&self, timeout: Duration) -> anyhow::Result<Option<SafetyMsg>> {
        poll(timeout, || Ok(self.safety.latest()?.map(|h| h.axes[0])))
    }

    /// The newest state of the first axis, waiting up to `timeout` for one.
    pub fn state(&self, timeout: Duration) -> anyhow::Result<Option<StateMsg>> {
        poll(timeout, || Ok(self.state.latest()?.map(|s| s.axes[0])))
    }

    /// The newest status of `role` (its pid, counts), if one arrived.
    pub fn status_of(&mut self, role: Role) -> anyhow::Result<Option<StatusMsg>> {
        while self.next_status()?.is_some() {}
        Ok(self.statuses.iter().find(|s| s.role == role as u32).copied())
    }

    /// The next status received, if any (also kept for [`Operator::status_of`]).
    pub fn next_status(&mut self) -> anyhow::Result<Option<StatusMsg>> {
        let next = self.status.try_next()?;
        if let Some(s) = next {
            self.statuses.retain(|o| o.role != s.role);
            self.statuses.push(s);
        }
        Ok(next)
    }

    /// The next answer received, if any (for a caller that matches answers itself, like the dashboard).
    pub fn next_ack(&self) -> anyhow::Result<Option<AckMsg>> {
        Ok(self.ack.try_next()?)
    }

    /// The next heartbeats received (every axis's of a cycle), if any.
    pub fn next_safety(&self) -> anyhow::Result<Option<Axes<SafetyMsg>>> {
        Ok(self.safety.try_next()?)
    }

    /// Send e-stop or reset without waiting; returns the request id.
    pub fn send_operator(&mut self, action: OperatorAction) -> anyhow::Result<u64> {
        let id = self.next_id();
        self.operator.send(OperatorMsg { request_id: id, t_ns: now_ns(), action: action as u32, reserved: 0 })?;
        Ok(id)
    }

    /// Send a parameter request (id and time filled in) without waiting; returns the id.
    pub fn send_params(&mut self, mut p: ParamsMsg) -> anyhow::Result<u64> {
        p.request_id = self.next_id();
        p.t_ns = now_ns();
        self.params.send(p)?;
        Ok(p.request_id)
    }

    /// Send a setpoint request (id and time filled in) without waiting; returns the id.
    pub fn send_setpoint(&mut self, mut s: SetpointMsg) -> anyhow::Result<u64> {
        s.request_id = self.next_id();
        s.t_ns = now_ns();
        self.setpoint.send(s)?;
        Ok(s.request_id)
    }

    /// Send e-stop or reset and wait for the supervisor's answer.
    pub fn request(&mut self, action: OperatorAction, timeout: Duration) -> anyhow::Result<Answer<SafetyMsg>> {
        let id = self.send_operator(action)?;
        let answer = poll(timeout, || {
            while let Some(h) = self.safety.try_next()?.map(|h| h.axes[0]) {
                if h.operator_request_id == id {
                    return Ok(Some(if h.operator_result == OPERATOR_REFUSED {
                        Answer::Refused(h.text.as_string())
                    } else {
                        Answer::Done(h)
                    }));
                }
            }
            Ok(None)
        })?;
        match answer {
            Some(a) => Ok(a),
            None => bail!("no answer from the supervisor within {timeout:?} (is the stack running?)"),
        }
    }

    /// Send a parameter request (request id filled in) and wait for the answers of observer and controller.
    pub fn params(&mut self, p: ParamsMsg, timeout: Duration) -> anyhow::Result<Vec<AckMsg>> {
        self.params_on(p, 1, timeout)
    }

    /// [`Operator::params`] on a robot of `axes` axes: the answers of the
    /// axis the request names, or of every axis for [`AXIS_ALL`].
    pub fn params_on(&mut self, p: ParamsMsg, axes: usize, timeout: Duration) -> anyhow::Result<Vec<AckMsg>> {
        let id = self.send_params(p)?;
        let on: Vec<u32> = if p.axis == AXIS_ALL { (0..axes as u32).collect() } else { vec![p.axis] };
        self.acks(id, &[Role::Observer, Role::Controller], &on, timeout)
    }

    /// Send a setpoint request (request id filled in) and wait for the controller's answer.
    pub fn setpoint(&mut self, s: SetpointMsg, timeout: Duration) -> anyhow::Result<AckMsg> {
        let id = self.send_setpoint(s)?;
        let mut acks = self.acks(id, &[Role::Controller], &[s.axis], timeout)?;
        Ok(acks.remove(0))
    }

    /// The answers to request `id` of every role of `from` on every axis of `on`.
    fn acks(&self, id: u64, from: &[Role], on: &[u32], timeout: Duration) -> anyhow::Result<Vec<AckMsg>> {
        let mut got: Vec<AckMsg> = Vec::new();
        let has = |got: &[AckMsg], r: Role, axis: u32| got.iter().any(|g| g.role == r as u32 && g.axis == axis);
        let all = poll(timeout, || {
            while let Some(a) = self.ack.try_next()? {
                if a.request_id == id && !got.iter().any(|g| g.role == a.role && g.axis == a.axis) {
                    got.push(a);
                }
            }
            Ok(from.iter().all(|r| on.iter().all(|x| has(&got, *r, *x))).then_some(()))
        })?;
        if all.is_some() {
            got.sort_by_key(|a| (a.axis, a.role));
            return Ok(got);
        }
        let missing: Vec<&str> =
            from.iter().filter(|r| !on.iter().all(|x| has(&got, **r, *x))).map(|r| r.name()).collect();
        bail!("no answer from {} within {timeout:?} (is the stack running?)", missing.join(", "))
    }
}
