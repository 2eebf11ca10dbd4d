//! An operator's connection to a running stack: e-stop and reset requests
//! to the supervisor, parameter and setpoint requests to observer and
//! controller, each answered within a bounded wait (or, for the dashboard,
//! sent without waiting and matched to the answers as they come). Used by
//! `sea estop`, `sea reset`, `sea param`, the dashboard, the fault tests and
//! benchmarks.

use std::time::{Duration, Instant};

use crate::clock::now_ns;
use crate::services::{Receiver, Sender, Stack, Topic};
use anyhow::bail;
use sea_core::msg::{
    AckMsg, OperatorAction, OperatorMsg, ParamsMsg, Role, SafetyMsg, SetpointMsg, StateMsg, StatusMsg, OPERATOR_REFUSED,
};

/// How an answered request ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer<T> {
    /// Done; the message that says so.
    Done(T),
    /// Refused, with the reason.
    Refused(String),
}

/// A connection to stack `prefix` as an operator.
pub struct Operator {
    _stack: Stack,
    operator: Sender<OperatorMsg>,
    params: Sender<ParamsMsg>,
    setpoint: Sender<SetpointMsg>,
    safety: Receiver<SafetyMsg>,
    ack: Receiver<AckMsg>,
    state: Receiver<StateMsg>,
    status: Receiver<StatusMsg>,
    statuses: Vec<StatusMsg>,
    last_id: u64,
}

impl Operator {
    /// Join stack `prefix` as node `name`.
    pub fn connect(prefix: &str, name: &str) -> anyhow::Result<Self> {
        let stack = Stack::join(prefix, name)?;
        Ok(Self {
            operator: stack.sender(Topic::Operator)?,
            params: stack.sender(Topic::Params)?,
            setpoint: stack.sender(Topic::Setpoint)?,
            safety: stack.receiver(Topic::Safety, 64)?,
            ack: stack.receiver(Topic::Ack, 64)?,
            state: stack.receiver(Topic::State, 1)?,
            status: stack.receiver(Topic::Status, 64)?,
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

    /// The newest heartbeat, waiting up to `timeout` for one.
    pub fn safety(&self, timeout: Duration) -> anyhow::Result<Option<SafetyMsg>> {
        let until = Instant::now() + timeout;
        let mut newest = None;
        loop {
            if let Some(h) = self.safety.latest()? {
                newest = Some(h);
            }
            if newest.is_some() || Instant::now() >= until {
                return Ok(newest);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The newest state, waiting up to `timeout` for one.
    pub fn state(&self, timeout: Duration) -> anyhow::Result<Option<StateMsg>> {
        let until = Instant::now() + timeout;
        loop {
            if let Some(s) = self.state.latest()? {
                return Ok(Some(s));
            }
            if Instant::now() >= until {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The newest status of `role` (its pid, counts), if one arrived.
    pub fn status_of(&mut self, role: Role) -> anyhow::Result<Option<StatusMsg>> {
        while let Some(s) = self.status.try_next()? {
            self.statuses.retain(|o| o.role != s.role);
            self.statuses.push(s);
        }
        Ok(self.statuses.iter().find(|s| s.role == role as u32).copied())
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
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            while let Some(h) = self.safety.try_next()? {
                if h.operator_request_id == id {
                    return Ok(if h.operator_result == OPERATOR_REFUSED {
                        Answer::Refused(h.text.as_string())
                    } else {
                        Answer::Done(h)
                    });
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        bail!("no answer from the supervisor within {timeout:?} (is the stack running?)")
    }

    /// Send a parameter request (request id filled in) and wait for the answers of observer and controller.
    pub fn params(&mut self, p: ParamsMsg, timeout: Duration) -> anyhow::Result<Vec<AckMsg>> {
        let id = self.send_params(p)?;
        self.acks(id, &[Role::Observer, Role::Controller], timeout)
    }

    /// Send a setpoint request (request id filled in) and wait for the controller's answer.
    pub fn setpoint(&mut self, s: SetpointMsg, timeout: Duration) -> anyhow::Result<AckMsg> {
        let id = self.send_setpoint(s)?;
        let mut acks = self.acks(id, &[Role::Controller], timeout)?;
        Ok(acks.remove(0))
    }

    fn acks(&self, id: u64, from: &[Role], timeout: Duration) -> anyhow::Result<Vec<AckMsg>> {
        let until = Instant::now() + timeout;
        let mut got: Vec<AckMsg> = Vec::new();
        while Instant::now() < until {
            while let Some(a) = self.ack.try_next()? {
                if a.request_id == id && !got.iter().any(|g| g.role == a.role) {
                    got.push(a);
                }
            }
            if from.iter().all(|r| got.iter().any(|g| g.role == *r as u32)) {
                got.sort_by_key(|a| a.role);
                return Ok(got);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let missing: Vec<&str> =
            from.iter().filter(|r| !got.iter().any(|g| g.role == **r as u32)).map(|r| r.name()).collect();
        bail!("no answer from {} within {timeout:?} (is the stack running?)", missing.join(", "))
    }
}
