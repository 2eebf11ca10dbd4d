//! Command the actuators of a running SEA stack from your own program.
//!
//! A [`Client`] joins the stack `sea up --prefix P` runs (iceoryx2 shared
//! memory on this machine), streams references to its axes and reads every
//! cycle's state. One application owns an axis at a time: the first valid
//! reference takes it, and another application's reference for it is
//! refused naming the owner. A reference stays valid for its `valid_s` (or
//! `reference.timeout_ms`); when the owner falls silent beyond that, the axis
//! takes up `reference.on_silence` (hold, by default) and is free again.
//!
//! ```no_run
//! use sea_client::{Client, Reference};
//!
//! let mut client = Client::connect("default", "gait")?;
//! for i in 0..5000 {
//!     let state = client.next_state(std::time::Duration::from_millis(100))?;
//!     let t = i as f64 * 0.002;
//!     let f = 0.007 + 0.003 * (2.0 * std::f64::consts::PI * t).sin();
//!     client.command(0, Reference::force(f))?;
//!     if let Some(s) = state.first() {
//!         println!("deflection {:.4} rad, link {:.3} rad", s.deflection_rad, s.q2_rad);
//!     }
//! }
//! for refusal in client.refusals()? {
//!     eprintln!("refused: {refusal}");
//! }
//! # Ok::<(), sea_client::ClientError>(())
//! ```

use std::time::{Duration, Instant};

use sea_core::msg::{
    AckMsg, Axes, OperatorAction, OperatorMsg, ReferenceMode, ReferenceMsg, Role, StateMsg, Text, AXES_MAX,
    REFERENCE_FLAG_DERIVATIVES,
};
use sea_ipc::clock::now_ns;
use sea_ipc::services::{Receiver, Sender, Stack};

/// What can go wrong talking to a stack.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The shared-memory transport failed (no such stack, a version mismatch, ...).
    #[error("the stack's transport: {0}")]
    Ipc(#[from] sea_ipc::IpcError),
    /// No state arrived within the wait.
    #[error("no state from stack `{prefix}` within {waited:?} (is `sea up --prefix {prefix}` running?)")]
    NoState {
        /// The stack's prefix.
        prefix: String,
        /// How long it waited.
        waited: Duration,
    },
    /// An axis the stack does not have.
    #[error("axis {axis}: the stack has {axes} axes")]
    NoSuchAxis {
        /// The axis asked for.
        axis: usize,
        /// How many the stack has.
        axes: usize,
    },
    /// An application name that cannot be carried (empty, or longer than the message's text).
    #[error("application name {name:?}: 1..={max} bytes of UTF-8")]
    BadName {
        /// The name given.
        name: String,
        /// The longest allowed, bytes.
        max: usize,
    },
}

/// One axis's reference, as an application asks it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    /// Torque off on the axis (drive-io's safe state).
    Disable,
    /// A gentle impedance about where the link is when the hold begins.
    Hold,
    /// A spring force, N m; with its first two derivatives (N m/s, N m/s^2)
    /// when the application knows them, else the stack's prefilter makes them.
    Force {
        /// F_des, N m.
        f_nm: f64,
        /// F_des' and F_des'', if known.
        derivatives: Option<(f64, f64)>,
    },
    /// F_des = f_ff + K (q_des - q2) + D (q2'_des - q2'), every cycle.
    Impedance {
        /// The link's desired angle, rad.
        q_rad: f64,
        /// The link's desired speed, rad/s.
        qd_rad_s: f64,
        /// Stiffness, N m/rad.
        k_nm_per_rad: f64,
        /// Damping, N m s/rad.
        d_nms_per_rad: f64,
        /// Feed-forward force, N m.
        f_ff_nm: f64,
    },
}

impl Reference {
    /// A spring force, N m (the prefilter makes its derivatives).
    pub fn force(f_nm: f64) -> Self {
        Reference::Force { f_nm, derivatives: None }
    }

    /// A spring (K, N m/rad) and damper (D, N m s/rad) about `q_rad`, at rest.
    pub fn impedance(q_rad: f64, k_nm_per_rad: f64, d_nms_per_rad: f64) -> Self {
        Reference::Impedance { q_rad, qd_rad_s: 0.0, k_nm_per_rad, d_nms_per_rad, f_ff_nm: 0.0 }
    }

    /// The message slot of this reference (its number and instant are the client's).
    fn slot(&self) -> ReferenceMsg {
        let mut m = ReferenceMsg::default();
        match *self {
            Reference::Disable => m.mode = ReferenceMode::Disable as u32,
            Reference::Hold => m.mode = ReferenceMode::Hold as u32,
            Reference::Force { f_nm, derivatives } => {
                m.mode = ReferenceMode::Force as u32;
                let (df, ddf) = derivatives.unwrap_or((0.0, 0.0));
                m.f_nm = [f_nm, df, ddf];
                if derivatives.is_some() {
                    m.flags |= REFERENCE_FLAG_DERIVATIVES;
                }
            }
            Reference::Impedance { q_rad, qd_rad_s, k_nm_per_rad, d_nms_per_rad, f_ff_nm } => {
                m.mode = ReferenceMode::Impedance as u32;
                m.f_nm[0] = f_ff_nm;
                m.q_rad = q_rad;
                m.qd_rad_s = qd_rad_s;
                m.k_nm_per_rad = k_nm_per_rad;
                m.d_nms_per_rad = d_nms_per_rad;
            }
        }
        m
    }
}

/// One axis's state of a cycle, in plain numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisState {
    /// The cycle.
    pub seq: u64,
    /// Its sample instant, monotonic ns.
    pub t_ns: u64,
    /// Motor angle q1, rad.
    pub q1_rad: f64,
    /// Link angle q2, rad.
    pub q2_rad: f64,
    /// Motor speed, rad/s.
    pub dq1_rad_s: f64,
    /// Link speed, rad/s.
    pub dq2_rad_s: f64,
    /// The spring's deflection q1 - q2, rad (times the spring's stiffness:
    /// the force the controller tracks).
    pub deflection_rad: f64,
    /// The torque drive-io applied in the period before, N m.
    pub u_applied_nm: f64,
    /// `STATE_FLAG_*` bits (safe state, fallback, ...).
    pub flags: u32,
}

/// Every axis's state of one message, in plain numbers.
fn plain(s: &Axes<StateMsg>) -> Vec<AxisState> {
    s.as_slice()
        .iter()
        .map(|m| {
            let x = m.state();
            AxisState {
                seq: m.seq,
                t_ns: m.t_ns,
                q1_rad: x.q1_rad,
                dq1_rad_s: x.dq1_rad_s,
                q2_rad: x.q2_rad,
                dq2_rad_s: x.dq2_rad_s,
                deflection_rad: x.q1_rad - x.q2_rad,
                u_applied_nm: m.u_applied_nm,
                flags: m.flags,
            }
        })
        .collect()
}

/// A reference the stack refused: nothing of it was applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The reference's number ([`Client::command`] returns it).
    pub seq: u64,
    /// The axis.
    pub axis: u32,
    /// Why.
    pub reason: String,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "reference {} for axis {}: {}", self.seq, self.axis, self.reason)
    }
}

/// A connection to a running stack as application `app`.
pub struct Client {
    prefix: String,
    app: Text,
    reference: Sender<Axes<ReferenceMsg>>,
    operator: Sender<OperatorMsg>,
    state: Receiver<Axes<StateMsg>>,
    ack: Receiver<AckMsg>,
    /// The number of the last reference sent (a monotonic instant: unique across applications).
    last_seq: u64,
    /// Every reference number this client sent from, and its newest.
    first_seq: u64,
    axes: usize,
    valid_s: f64,
    _stack: Stack,
}

impl Client {
    /// Join the stack `prefix` as application `app` (its name is what a
    /// refusal for another application names), once it runs: waits up to 5 s
    /// for its first state.
    pub fn connect(prefix: &str, app: &str) -> Result<Self, ClientError> {
        if app.is_empty() || app.len() > Text::CAPACITY {
            return Err(ClientError::BadName { name: app.into(), max: Text::CAPACITY });
        }
        let stack = Stack::join(prefix, &format!("app-{}-{}", app, std::process::id()))?;
        let mut client = Self {
            prefix: prefix.into(),
            app: Text::new(app),
            reference: stack.sender()?,
            operator: stack.sender()?,
            state: stack.receiver(64)?,
            ack: stack.receiver(256)?,
            last_seq: 0,
            first_seq: now_ns(),
            axes: 0,
            valid_s: 0.0,
            _stack: stack,
        };
        let first = client.next_state(Duration::from_secs(5))?;
        client.axes = first.len();
        Ok(client)
    }

    /// How many axes the stack has.
    pub fn axes(&self) -> usize {
        self.axes
    }

    /// How long each reference stays valid, s (0: the stack's
    /// `reference.timeout_ms`); the stack caps it at `reference.timeout_max_ms`.
    pub fn set_validity(&mut self, valid_s: f64) {
        self.valid_s = valid_s;
    }

    /// Send `reference` for `axis`; returns its number (a refusal names it).
    pub fn command(&mut self, axis: usize, reference: Reference) -> Result<u64, ClientError> {
        self.command_axes(&[(axis, reference)])
    }

    /// Send one reference for each of several axes, in one message; returns its number.
    pub fn command_axes(&mut self, references: &[(usize, Reference)]) -> Result<u64, ClientError> {
        let count = references.iter().map(|(a, _)| a + 1).max().unwrap_or(0);
        if let Some((axis, _)) = references.iter().find(|(a, _)| *a >= self.axes.max(1) || *a >= AXES_MAX) {
            return Err(ClientError::NoSuchAxis { axis: *axis, axes: self.axes });
        }
        let seq = now_ns().max(self.last_seq + 1);
        self.last_seq = seq;
        let mut msg = Axes::<ReferenceMsg>::new(count);
        for (axis, r) in references {
            let mut slot = r.slot();
            slot.app = self.app;
            slot.seq = seq;
            slot.t_ns = now_ns();
            slot.valid_s = self.valid_s;
            msg.axes[*axis] = slot;
        }
        self.reference.send(msg)?;
        Ok(seq)
    }

    /// The newest state (every axis's), if one came since the last call.
    pub fn state(&mut self) -> Result<Option<Vec<AxisState>>, ClientError> {
        Ok(self.state.latest()?.map(|s| plain(&s)))
    }

    /// The newest state (every axis's) that came since the last call,
    /// waiting up to `timeout` for one if none did.
    pub fn next_state(&mut self, timeout: Duration) -> Result<Vec<AxisState>, ClientError> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.state.latest()? {
                return Ok(plain(&s));
            }
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::NoState { prefix: self.prefix.clone(), waited: timeout });
            }
            self.state.wait(left.min(Duration::from_millis(10)))?;
        }
    }

    /// The refusals of this client's references since the last call.
    pub fn refusals(&mut self) -> Result<Vec<Refusal>, ClientError> {
        let mut out = Vec::new();
        while let Some(a) = self.ack.try_next()? {
            let ours = a.role == Role::Controller as u32 && (self.first_seq..=self.last_seq).contains(&a.request_id);
            if ours && a.accepted == 0 {
                out.push(Refusal { seq: a.request_id, axis: a.axis, reason: a.text.as_string() });
            }
        }
        Ok(out)
    }

    /// E-stop the stack (latched, as the dashboard's; `sea reset` clears it).
    pub fn estop(&mut self) -> Result<(), ClientError> {
        let msg =
            OperatorMsg { request_id: now_ns(), t_ns: now_ns(), action: OperatorAction::EStop as u32, reserved: 0 };
        self.operator.send(msg)?;
        Ok(())
    }
}
