//! The message contract between the processes: fixed-size `#[repr(C)]`
//! structs sent zero-copy over iceoryx2. Every message carries the cycle
//! `seq` it belongs to and a monotonic timestamp `t_ns` (CLOCK_MONOTONIC, ns)
//! so every stage can tell fresh from stale and latency can be measured per hop.
//!
//! The iceoryx2 type names carry [`CONTRACT_VERSION`]: a binary built against
//! another layout is refused when it opens a service (`IncompatibleTypes`).
//! The sizes are checked at compile time.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::model::DisturbanceTorques;
use crate::{Estimate, ForceRef, State};

/// Version of the message layouts; part of every iceoryx2 type name.
pub const CONTRACT_VERSION: u32 = 6;

/// The most axes a robot has: the capacity of every per-cycle message.
pub const AXES_MAX: usize = 16;

/// A request's `axis` for every axis of the robot.
pub const AXIS_ALL: u32 = u32::MAX;

/// Whether a request naming `axis` (an index, or [`AXIS_ALL`]) is for axis `i`.
pub fn names_axis(axis: u32, i: usize) -> bool {
    axis == AXIS_ALL || u32::try_from(i).is_ok_and(|i| i == axis)
}

/// Answer a request naming `axis` (an index, or [`AXIS_ALL`]) on every
/// stage it names: `apply` applies it to one stage and returns the answer,
/// which goes to `send` stamped with the stage's axis index. Stops at the
/// first error of `send`.
pub fn answer_on_axes<S, E>(
    stages: &mut [S],
    axis: u32,
    mut apply: impl FnMut(&mut S) -> AckMsg,
    mut send: impl FnMut(AckMsg) -> Result<(), E>,
) -> Result<(), E> {
    for (i, stage) in stages.iter_mut().enumerate().filter(|(i, _)| names_axis(axis, *i)) {
        send(AckMsg { axis: i as u32, ..apply(stage) })?;
    }
    Ok(())
}

/// A per-axis message of a per-cycle topic: it travels in [`Axes`], every
/// axis's in one message per cycle.
pub trait AxisMessage: ZeroCopySend + Copy + Default + std::fmt::Debug + 'static {
    /// The iceoryx2 type name of its [`Axes`] (with the contract version).
    const AXES_TYPE_NAME: &'static str;
}

/// Every axis's message of one cycle, in one fixed-size message: a fixed
/// capacity of [`AXES_MAX`], the first `count` used (axis order of the
/// config). One message per cycle and topic whatever the number of axes
/// (measured against a topic per axis: README, "Many axes").
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Axes<M> {
    /// Axes used.
    pub count: u32,
    /// Padding.
    pub reserved: u32,
    /// The messages, axis by axis; beyond `count` unused.
    pub axes: [M; AXES_MAX],
}

// SAFETY: `#[repr(C)]` of two u32 and an array of `M`, itself ZeroCopySend
// (plain values, no pointers), so it is valid in any process that maps it;
// the type name carries the contract version like every message's.
#[allow(unsafe_code)]
unsafe impl<M: AxisMessage> ZeroCopySend for Axes<M> {
    unsafe fn type_name() -> &'static str {
        M::AXES_TYPE_NAME
    }
}

impl<M: AxisMessage> Default for Axes<M> {
    fn default() -> Self {
        Self { count: 0, reserved: 0, axes: [M::default(); AXES_MAX] }
    }
}

impl<M: AxisMessage> Axes<M> {
    /// `count` default messages (clamped to [`AXES_MAX`]).
    pub fn new(count: usize) -> Self {
        Self { count: count.min(AXES_MAX) as u32, ..Self::default() }
    }

    /// One axis's message.
    pub fn one(m: M) -> Self {
        let mut a = Self::new(1);
        a.axes[0] = m;
        a
    }

    /// The used messages.
    pub fn as_slice(&self) -> &[M] {
        &self.axes[..(self.count as usize).min(AXES_MAX)]
    }

    /// The used messages, to fill in.
    pub fn as_mut_slice(&mut self) -> &mut [M] {
        let n = (self.count as usize).min(AXES_MAX);
        &mut self.axes[..n]
    }

    /// Axis `i`'s message, if used.
    pub fn get(&self, i: usize) -> Option<&M> {
        self.as_slice().get(i)
    }

    /// A copy that reads only the used axes (the others are left default):
    /// what a receiver copies out of shared memory.
    pub fn compact_copy(&self) -> Self {
        let mut out = Self::new(self.count as usize);
        let n = out.count as usize;
        out.axes[..n].copy_from_slice(&self.axes[..n]);
        out
    }
}

macro_rules! axis_messages {
    ($($t:ty = $name:literal),*) => {
        $(impl AxisMessage for $t {
            const AXES_TYPE_NAME: &'static str = $name;
        })*
    };
}
axis_messages!(
    StateMsg = "sea::States.v6",
    PredictionMsg = "sea::Predictions.v6",
    CommandMsg = "sea::Commands.v6",
    HorizonMsg = "sea::Horizons.v6",
    SafetyMsg = "sea::Safeties.v6",
    ReferenceMsg = "sea::References.v6"
);

/// `truth` is valid (simulated plant).
pub const STATE_FLAG_TRUTH: u32 = 1;
/// The last period ran on the fallback (the command was late or missing).
pub const STATE_FLAG_FALLBACK: u32 = 2;
/// The drive is in its safe state (zero torque or the damped stop).
pub const STATE_FLAG_SAFE: u32 = 4;
/// The last period had no fresh enable from the supervisor.
pub const STATE_FLAG_DISABLED: u32 = 8;
/// The last command was beyond drive-io's torque clamp.
pub const STATE_FLAG_CLAMPED: u32 = 16;
/// The fieldbus exchange of this cycle failed (frame lost, working counter
/// wrong, drive out of OP): `x` is the last valid measurement.
pub const STATE_FLAG_BUS_FAULT: u32 = 32;
/// The drive reports a fault (CiA 402 Fault); its error code is in `drive_error`.
pub const STATE_FLAG_DRIVE_FAULT: u32 = 64;
/// The last period ran on the controller's horizon (no fresh command; see [`HorizonMsg`]).
pub const STATE_FLAG_HORIZON: u32 = 128;
/// drive-io's own limit check (the supervisor's rules) found a violation:
/// safe state until the supervisor enables again after it.
pub const STATE_FLAG_LIMIT: u32 = 256;
/// drive-io's last state of an orderly stop: the silence that follows is not a fault.
pub const STATE_FLAG_END: u32 = 512;

/// drive-io → everyone: the sampled state of cycle `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::State.v6")]
#[repr(C)]
pub struct StateMsg {
    /// Cycle number k.
    pub seq: u64,
    /// Sample instant, monotonic ns.
    pub t_ns: u64,
    /// When the sample was due (drive-io's schedule), monotonic ns; `t_ns - due_ns` is its lateness.
    pub due_ns: u64,
    /// Measured `[q1, q1', q2, q2']`, rad and rad/s.
    pub x: [f64; 4],
    /// Torque applied over the last period (k-1 to k), N m.
    pub u_applied_nm: f64,
    /// Simulated truth `[q1, q1', q2, q2', F_spring, F_ext]` (valid with [`STATE_FLAG_TRUTH`]).
    pub truth: [f64; 6],
    /// `STATE_FLAG_*` bits.
    pub flags: u32,
    /// Deadline misses so far.
    pub misses: u32,
    /// The drive's error code (0x603F) while it reports a fault (0: none).
    pub drive_error: u32,
    /// Padding.
    pub reserved: u32,
}

/// observer → controller: the prediction of cycle `seq`'s estimate, the part
/// that does not depend on x(seq) (split-phase DOb, `observer` crate docs).
/// The controller completes it with the state of that cycle:
/// `est = p + M (x - x_ref) + N (u_applied - u_assumed)`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Prediction.v6")]
#[repr(C)]
pub struct PredictionMsg {
    /// The cycle whose estimate it predicts (one after the state it was computed from).
    pub seq: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// `p` of `dis^` per channel.
    pub dis: [f64; 4],
    /// `p` of `dis^'` per channel.
    pub dis_dot: [f64; 4],
    /// `p` of `dis^''` per channel.
    pub dis_ddot: [f64; 4],
    /// The state the prediction is relative to (that of cycle `seq - 1`), rad and rad/s.
    pub x_ref: [f64; 4],
    /// `p` of the observer's state estimate `[q1, q1', q2, q2']` (with
    /// [`PREDICTION_FLAG_STATE`]; zero otherwise), rad and rad/s.
    pub x_hat: [f64; 4],
    /// Torque assumed over the last period (the command of cycle `seq - 1`), N m.
    pub u_assumed_nm: f64,
    /// Bandwidth of the update, rad/s: the completion must use the same.
    pub bandwidth_rad_s: f64,
    /// `PREDICTION_FLAG_*` bits.
    pub flags: u32,
    /// Padding.
    pub reserved: u32,
}

/// The estimate is valid (the observer accepted its inputs and has settled).
pub const PREDICTION_FLAG_VALID: u32 = 1;
/// The observer (re)seeded on the state of `seq` itself: the fields are the
/// complete estimate of that cycle (no completion), published after its state.
pub const PREDICTION_FLAG_SEED: u32 = 2;
/// The observer estimates the state too (`x_hat`; the ESO): the controller
/// feeds that estimate back instead of the measured state.
pub const PREDICTION_FLAG_STATE: u32 = 4;

/// controller → drive-io: the torque command of cycle `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Command.v6")]
#[repr(C)]
pub struct CommandMsg {
    /// Cycle number k it answers.
    pub seq: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// Torque command, N m.
    pub u_nm: f64,
    /// Flat output y, rad.
    pub y_rad: f64,
    /// `F_des, F_des', F_des''` used.
    pub f_des: [f64; 3],
    /// Reference state.
    pub x_ref: [f64; 4],
    /// Disturbance torques used `[d1^, d2^, d2^', d2^'']`, N m, N m/s, N m/s^2.
    pub disturbance: [f64; 4],
    /// 1 when clipped at the output limit.
    pub saturated: u32,
    /// 1 when the controller refused its input (u is then 0).
    pub fault: u32,
    /// `COMMAND_FLAG_*` bits.
    pub flags: u32,
    /// The controller's mode ([`ControllerMode`] as u32).
    pub mode: u32,
}

/// The controller had no complete estimate of this cycle (its prediction was
/// late, missing or invalid): the estimates are extrapolated or, beyond the
/// budget, the controller runs as a deflection controller.
pub const COMMAND_FLAG_NO_ESTIMATE: u32 = 1;
/// The axis's application asked for torque off ([`ReferenceMode::Disable`]):
/// drive-io applies its safe state on the axis.
pub const COMMAND_FLAG_DISABLE: u32 = 2;

/// What the controller's disturbance compensation does in a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum ControllerMode {
    /// The complete estimate of the cycle.
    Normal = 0,
    /// No prediction for the cycle: the estimates extrapolated
    /// (`controller.extrapolation`), within `controller.extrapolation_cycles`.
    Extrapolating = 1,
    /// Beyond the budget: a collocated deflection controller, d1^ fading out.
    Degraded = 2,
    /// Estimates are back: blending from the deflection controller to them.
    BlendingBack = 3,
    /// drive-io is in its safe state: re-seeding from the measured state every cycle.
    Reseeding = 4,
}

impl ControllerMode {
    /// Every mode, in `as u32` order.
    pub const ALL: [ControllerMode; 5] =
        [Self::Normal, Self::Extrapolating, Self::Degraded, Self::BlendingBack, Self::Reseeding];

    /// The mode with this number, if any.
    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.get(v as usize).copied()
    }

    /// A short name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Normal => "normal",
            Self::Extrapolating => "extrapolating",
            Self::Degraded => "degraded",
            Self::BlendingBack => "blending back",
            Self::Reseeding => "re-seeding",
        }
    }
}

/// Cycles a [`HorizonMsg`] holds.
pub const HORIZON_CAPACITY: usize = 48;

/// controller → drive-io, right after the command of cycle `seq`: the
/// references and feed-forward of the next cycles and the feedback gain, so
/// drive-io can go on with `u = u_ff - K (x - x_ref)` from the measured state
/// while commands are late (for `drive.command_budget_cycles`). Not recorded:
/// it is derived from the command's inputs.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("sea::Horizon.v6")]
#[repr(C)]
pub struct HorizonMsg {
    /// The command's cycle k; entry i is for cycle k + 1 + i.
    pub seq: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// Feedback gain K (state order q1, q1', q2, q2').
    pub gain: [f64; 4],
    /// Valid entries.
    pub len: u32,
    /// Padding.
    pub reserved: u32,
    /// Feed-forward torque per cycle, N m.
    pub u_ff_nm: [f64; HORIZON_CAPACITY],
    /// Reference state per cycle, rad and rad/s.
    pub x_ref: [[f64; 4]; HORIZON_CAPACITY],
}

impl Default for HorizonMsg {
    fn default() -> Self {
        Self {
            seq: 0,
            t_ns: 0,
            gain: [0.0; 4],
            len: 0,
            reserved: 0,
            u_ff_nm: [0.0; HORIZON_CAPACITY],
            x_ref: [[0.0; 4]; HORIZON_CAPACITY],
        }
    }
}

impl HorizonMsg {
    /// The torque for cycle `seq` at measured state `x` (clamping is the
    /// caller's), if this horizon covers that cycle.
    pub fn torque_nm(&self, seq: u64, x: &State) -> Option<f64> {
        let i = seq.checked_sub(self.seq + 1)? as usize;
        if i >= (self.len as usize).min(HORIZON_CAPACITY) {
            return None;
        }
        let r = &self.x_ref[i];
        let e = [x.q1_rad - r[0], x.dq1_rad_s - r[1], x.q2_rad - r[2], x.dq2_rad_s - r[3]];
        Some(self.u_ff_nm[i] - (0..4).map(|j| self.gain[j] * e[j]).sum::<f64>())
    }
}

/// Parameter request (tui → observer, controller); applied between cycles.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Params.v6")]
#[repr(C)]
pub struct ParamsMsg {
    /// Request number (increasing); 0 = none.
    pub request_id: u64,
    /// Request instant, monotonic ns.
    pub t_ns: u64,
    /// DOb bandwidth g, rad/s.
    pub dob_bandwidth_rad_s: f64,
    /// Closed-loop poles, rad/s.
    pub poles_rad_s: [f64; 4],
    /// Controller: index into `ControllerKind::ALL` (0 = dfdob).
    pub controller: u32,
    /// The axis it is for (0-based), or [`AXIS_ALL`].
    pub axis: u32,
}

/// A reason or message text, UTF-8, NUL-padded (96 bytes, fixed size).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Text([[u8; 32]; 3]);

impl Text {
    /// Capacity, bytes.
    pub const CAPACITY: usize = 96;

    /// `s`, cut at a character boundary to fit.
    pub fn new(s: &str) -> Self {
        let mut end = s.len().min(Self::CAPACITY);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        let mut t = Self::default();
        for (i, b) in s.as_bytes()[..end].iter().enumerate() {
            t.0[i / 32][i % 32] = *b;
        }
        t
    }

    /// Whether it holds no text (no allocation).
    pub fn is_empty(&self) -> bool {
        self.0[0][0] == 0
    }

    /// The text (empty if none).
    pub fn as_string(&self) -> String {
        let bytes: Vec<u8> = self.0.iter().flatten().copied().take_while(|&b| b != 0).collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }
}

/// supervisor → drive-io, everyone: the safety heartbeat, one per cycle.
/// drive-io applies torque only while a fresh one says `enable`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Safety.v6")]
#[repr(C)]
pub struct SafetyMsg {
    /// The cycle (state seq) it was decided on; with drive-io silent, the
    /// last state seq plus the cycles counted since.
    pub seq: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// 1: torque allowed; 0: safe state.
    pub enable: u32,
    /// Code of the latched trip (0: none), see `supervisor::Trip::code`.
    pub trip_code: u32,
    /// Cycle the trip latched at.
    pub trip_seq: u64,
    /// With `enable`, torque is allowed up to and including this cycle (the lease).
    pub lease_seq: u64,
    /// Roles whose messages are stale now, bit `1 << role`.
    pub stale_roles: u32,
    /// `SAFETY_FLAG_*` bits.
    pub flags: u32,
    /// The last operator request handled (0: none).
    pub operator_request_id: u64,
    /// Its outcome: 0 none, 1 done, 2 refused (the reason is in `text`).
    pub operator_result: u32,
    /// drive-io's silence when sent, cycles (0: this heartbeat answers a state).
    pub silent_cycles: u32,
    /// The trip reason, or why a reset was refused.
    pub text: Text,
}

/// The observer is lost and the policy lets the controller continue without it.
pub const SAFETY_FLAG_DEGRADED: u32 = 1;
/// The operator e-stop is latched.
pub const SAFETY_FLAG_ESTOP: u32 = 2;
/// Arming: no trip, but torque waits until every role has kept its
/// deadlines for `supervisor.arm_cycles` (or, `arm = "on_reset"`, for a reset).
pub const SAFETY_FLAG_ARMING: u32 = 4;
/// The latched trip is a silence or a miss streak explained by a measured
/// stall beyond its budget (the host, not the stack).
pub const SAFETY_FLAG_EXPLAINED: u32 = 8;

/// Operator request outcome: handled.
pub const OPERATOR_DONE: u32 = 1;
/// Operator request outcome: refused (reason in the text).
pub const OPERATOR_REFUSED: u32 = 2;

/// What an operator asks the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum OperatorAction {
    /// Trip now (latched like every other trip).
    EStop = 1,
    /// Clear the latched trip if every condition is clear.
    Reset = 2,
}

/// tui, `sea estop|reset` → supervisor: an operator request.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Operator.v6")]
#[repr(C)]
pub struct OperatorMsg {
    /// Request number (increasing, unique per sender); 0 = none.
    pub request_id: u64,
    /// Request instant, monotonic ns.
    pub t_ns: u64,
    /// [`OperatorAction`] as u32.
    pub action: u32,
    /// Padding.
    pub reserved: u32,
}

/// tui → controller: a new force reference: one of the configured scenarios
/// restarted now, or a constant force; the controller blends from the old
/// reference over `blend_s` so the reference stays smooth.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Setpoint.v6")]
#[repr(C)]
pub struct SetpointMsg {
    /// Request number (increasing); 0 = none.
    pub request_id: u64,
    /// Request instant, monotonic ns.
    pub t_ns: u64,
    /// Index into `ScenarioName::ALL`, [`SETPOINT_CONSTANT`] or [`SETPOINT_KEEP`].
    pub scenario: u32,
    /// Repeat the scenario when it finishes: [`REPEAT_UNCHANGED`] (0), [`REPEAT_ON`] or [`REPEAT_OFF`].
    pub repeat: u32,
    /// The constant force, N m (with [`SETPOINT_CONSTANT`]).
    pub f_nm: f64,
    /// Blend time from the old reference, s.
    pub blend_s: f64,
    /// The axis it is for (0-based), or [`AXIS_ALL`].
    pub axis: u32,
    /// Padding.
    pub reserved: u32,
}

/// [`SetpointMsg::scenario`]: hold a constant force.
pub const SETPOINT_CONSTANT: u32 = u32::MAX;
/// [`SetpointMsg::scenario`]: keep the reference as it is (a request that only changes [`SetpointMsg::repeat`]).
pub const SETPOINT_KEEP: u32 = u32::MAX - 1;
/// [`SetpointMsg::scenario`]: the operator takes the axis back from its
/// application (the scenario drives it again, blended from the reference in
/// use) and keeps it until [`SETPOINT_RELEASE`].
pub const SETPOINT_TAKE_BACK: u32 = u32::MAX - 2;
/// [`SetpointMsg::scenario`]: the operator gives a taken-back axis to
/// applications again (the reference stays as it is until one streams).
pub const SETPOINT_RELEASE: u32 = u32::MAX - 3;
/// [`SetpointMsg::repeat`]: leave the repeat as it is.
pub const REPEAT_UNCHANGED: u32 = 0;
/// [`SetpointMsg::repeat`]: restart the scenario when it finishes.
pub const REPEAT_ON: u32 = 1;
/// [`SetpointMsg::repeat`]: hold the scenario's end when it finishes.
pub const REPEAT_OFF: u32 = 2;

/// observer, controller → everyone: the answer to a parameter or setpoint request.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Ack.v6")]
#[repr(C)]
pub struct AckMsg {
    /// The request answered.
    pub request_id: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// The cycle the change took effect in (accepted requests).
    pub seq: u64,
    /// Which process answers ([`Role`] as u32).
    pub role: u32,
    /// 1 accepted and applied, 0 refused (the previous values stay).
    pub accepted: u32,
    /// DOb bandwidth in effect afterwards, rad/s (observer).
    pub dob_bandwidth_rad_s: f64,
    /// Poles in effect afterwards, rad/s (controller).
    pub poles_rad_s: [f64; 4],
    /// Controller in effect afterwards (index into `ControllerKind::ALL`; controller).
    pub controller: u32,
    /// The axis that answers (0-based).
    pub axis: u32,
    /// Why it was refused.
    pub text: Text,
}

/// What an application's reference asks of its axis ([`ReferenceMsg::mode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum ReferenceMode {
    /// Nothing for this axis in this message (the other axes' slots carry it).
    None = 0,
    /// Torque off: drive-io's safe state on this axis.
    Disable = 1,
    /// Impedance about the link position at the switch, with the configured
    /// gentle gains (`reference.hold_k_nm_per_rad`, `hold_d_nms_per_rad`).
    Hold = 2,
    /// A spring force: `f_nm` (F_des, and with [`REFERENCE_FLAG_DERIVATIVES`]
    /// F_des' and F_des'').
    Force = 3,
    /// F_des = `f_nm[0]` + K (q_des - q2) + D (q2'_des - q2'), every cycle
    /// from the newest estimate of the link.
    Impedance = 4,
}

impl ReferenceMode {
    /// Every mode, in `as u32` order.
    pub const ALL: [ReferenceMode; 5] = [
        ReferenceMode::None,
        ReferenceMode::Disable,
        ReferenceMode::Hold,
        ReferenceMode::Force,
        ReferenceMode::Impedance,
    ];

    /// The mode with this number, if any.
    pub fn from_u32(v: u32) -> Option<ReferenceMode> {
        Self::ALL.get(v as usize).copied()
    }

    /// Its name in answers, records and exports.
    pub fn name(self) -> &'static str {
        match self {
            ReferenceMode::None => "none",
            ReferenceMode::Disable => "disable",
            ReferenceMode::Hold => "hold",
            ReferenceMode::Force => "force",
            ReferenceMode::Impedance => "impedance",
        }
    }
}

/// [`ReferenceMsg::flags`]: `f_nm[1]` and `f_nm[2]` are F_des' and F_des''
/// (otherwise the prefilter makes them).
pub const REFERENCE_FLAG_DERIVATIVES: u32 = 1;

/// application → controller: one axis's reference, streamed (the
/// `sea/reference` topic carries every axis's slot of one message; a slot
/// with [`ReferenceMode::None`] says nothing for its axis). One application
/// owns an axis at a time; a reference stays valid for `valid_s`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Reference.v6")]
#[repr(C)]
pub struct ReferenceMsg {
    /// The application's name (it owns the axis while it streams).
    pub app: Text,
    /// The application's reference number (increasing; answers name it).
    pub seq: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// How long it stays valid, s (0: `reference.timeout_ms`).
    pub valid_s: f64,
    /// [`ReferenceMode`] as u32.
    pub mode: u32,
    /// `REFERENCE_FLAG_*` bits.
    pub flags: u32,
    /// Force: F_des, F_des', F_des'' (N m, N m/s, N m/s^2); impedance: the
    /// feed-forward force in `f_nm[0]`, N m.
    pub f_nm: [f64; 3],
    /// Impedance: the link's desired angle, rad.
    pub q_rad: f64,
    /// Impedance: the link's desired speed, rad/s.
    pub qd_rad_s: f64,
    /// Impedance: stiffness K, N m/rad.
    pub k_nm_per_rad: f64,
    /// Impedance: damping D, N m s/rad.
    pub d_nms_per_rad: f64,
}

/// controller → dashboard, applications: what drives an axis, about ten
/// times per second and whenever its owner changes.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Stream.v6")]
#[repr(C)]
pub struct StreamMsg {
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// References from the owner accepted so far.
    pub accepted: u64,
    /// References refused so far (every application's).
    pub refused: u64,
    /// The owner's reference rate over the last second, Hz.
    pub rate_hz: f64,
    /// The age of the owner's newest reference, ms (0 without an owner).
    pub age_ms: f64,
    /// The axis (0-based).
    pub axis: u32,
    /// What drives it: [`ReferenceMode`] as u32 of the application's (or of
    /// the silence action), [`ReferenceMode::None`] for the scenario.
    pub mode: u32,
    /// 1 while the operator holds the axis (taken back: applications are refused).
    pub operator: u32,
    /// Padding.
    pub reserved: u32,
    /// The application that owns it (empty: none).
    pub owner: Text,
    /// The first refusal's reason (empty: none yet).
    pub first_refusal: Text,
}

/// Status of one process, published about ten times per second.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Status.v6")]
#[repr(C)]
pub struct StatusMsg {
    /// Which process ([`Role`] as u32).
    pub role: u32,
    /// OS process id.
    pub pid: u32,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// Cycles handled.
    pub cycles: u64,
    /// Deadline misses (drive-io) or inputs that came too late (others).
    pub misses: u64,
    /// Latency of this stage, ns: median, p99, p99.9 and maximum since start.
    pub latency_ns: [u64; 4],
    /// CPU time used so far, ns.
    pub cpu_ns: u64,
    /// How late the process woke against its deadline, worst since the last status, ns.
    pub worst_late_ns: u64,
    /// Wake-ups more than one period late since start (stalls: the machine's or a stop).
    pub stalls: u64,
}

/// The processes of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum Role {
    /// The cycle owner.
    DriveIo = 1,
    /// The disturbance observer.
    Observer = 2,
    /// The force controller.
    Controller = 3,
    /// The safety supervisor.
    Supervisor = 4,
    /// The dashboard.
    Tui = 5,
}

impl Role {
    /// The process name.
    pub fn name(self) -> &'static str {
        match self {
            Role::DriveIo => "drive-io",
            Role::Observer => "observer",
            Role::Controller => "controller",
            Role::Supervisor => "supervisor",
            Role::Tui => "tui",
        }
    }
}

const _: () = assert!(std::mem::size_of::<StateMsg>() == 8 * 3 + 8 * 4 + 8 + 8 * 6 + 4 * 4);
const _: () = assert!(std::mem::size_of::<PredictionMsg>() == 8 * 2 + 8 * 20 + 8 * 2 + 4 * 2);
const _: () = assert!(std::mem::size_of::<HorizonMsg>() == 8 * 2 + 8 * 4 + 4 * 2 + 8 * 5 * HORIZON_CAPACITY);
const _: () = assert!(std::mem::size_of::<CommandMsg>() == 8 * 4 + 8 * 3 + 8 * 4 + 8 * 4 + 4 * 4);
const _: () = assert!(std::mem::size_of::<SafetyMsg>() == 8 * 2 + 4 * 2 + 8 * 2 + 4 * 2 + 8 + 4 * 2 + Text::CAPACITY);
const _: () = assert!(std::mem::size_of::<OperatorMsg>() == 8 * 2 + 4 * 2);
const _: () = assert!(std::mem::size_of::<SetpointMsg>() == 8 * 2 + 4 * 2 + 8 * 2 + 4 * 2);
const _: () = assert!(std::mem::size_of::<AckMsg>() == 8 * 3 + 4 * 2 + 8 * 5 + 4 * 2 + Text::CAPACITY);
const _: () = assert!(std::mem::size_of::<ParamsMsg>() == 8 * 3 + 8 * 4 + 4 * 2);
const _: () = assert!(std::mem::size_of::<ReferenceMsg>() == Text::CAPACITY + 8 * 3 + 4 * 2 + 8 * 7);
const _: () = assert!(std::mem::size_of::<StreamMsg>() == 8 * 3 + 8 * 2 + 4 * 4 + 2 * Text::CAPACITY);
const _: () = assert!(std::mem::size_of::<StatusMsg>() == 4 * 2 + 8 * 3 + 8 * 4 + 8 * 3);

impl Role {
    /// Every role, in `Role as u32` order.
    pub const ALL: [Role; 5] = [Role::DriveIo, Role::Observer, Role::Controller, Role::Supervisor, Role::Tui];

    /// The role with this number, if any.
    pub fn from_u32(v: u32) -> Option<Role> {
        Self::ALL.into_iter().find(|r| *r as u32 == v)
    }

    /// Its bit in [`SafetyMsg::stale_roles`].
    pub fn bit(self) -> u32 {
        1 << self as u32
    }
}

impl StateMsg {
    /// The measured state.
    pub fn state(&self) -> State {
        State { q1_rad: self.x[0], dq1_rad_s: self.x[1], q2_rad: self.x[2], dq2_rad_s: self.x[3] }
    }
}

impl PredictionMsg {
    /// The prediction, if valid.
    pub fn estimate(&self) -> Option<Estimate> {
        (self.flags & PREDICTION_FLAG_VALID != 0).then(|| Estimate {
            dis: self.dis.into(),
            dis_dot: self.dis_dot.into(),
            dis_ddot: self.dis_ddot.into(),
            state: (self.flags & PREDICTION_FLAG_STATE != 0).then(|| self.x_hat.into()),
        })
    }

    /// The state the prediction is relative to.
    pub fn reference_state(&self) -> State {
        State { q1_rad: self.x_ref[0], dq1_rad_s: self.x_ref[1], q2_rad: self.x_ref[2], dq2_rad_s: self.x_ref[3] }
    }

    /// Every value is finite.
    pub fn is_finite(&self) -> bool {
        use crate::model::all_finite;
        let head = [self.u_assumed_nm, self.bandwidth_rad_s];
        all_finite(&self.dis)
            & all_finite(&self.dis_dot)
            & all_finite(&self.dis_ddot)
            & all_finite(&self.x_ref)
            & all_finite(&self.x_hat)
            & all_finite(&head)
    }
}

impl CommandMsg {
    /// The force reference the command was computed for.
    pub fn reference(&self) -> ForceRef {
        ForceRef { f_nm: self.f_des[0], df_nm_s: self.f_des[1], ddf_nm_s2: self.f_des[2] }
    }

    /// The disturbance torques the command compensated.
    pub fn torques(&self) -> DisturbanceTorques {
        let [d1_nm, d2_nm, d2_dot_nm_s, d2_ddot_nm_s2] = self.disturbance;
        DisturbanceTorques { d1_nm, d2_nm, d2_dot_nm_s, d2_ddot_nm_s2 }
    }
}

/// A message that belongs to one cycle.
pub trait Sequenced {
    /// The cycle it belongs to.
    fn seq(&self) -> u64;
}

macro_rules! sequenced {
    ($($t:ty),*) => {
        $(impl Sequenced for $t {
            fn seq(&self) -> u64 {
                self.seq
            }
        })*
    };
}
sequenced!(StateMsg, PredictionMsg, CommandMsg, HorizonMsg, SafetyMsg);

/// Every axis's message is of the same cycle: that of the first.
impl<M: AxisMessage + Sequenced> Sequenced for Axes<M> {
    fn seq(&self) -> u64 {
        self.axes[0].seq()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_round_trips_and_cuts_at_a_char_boundary() {
        assert_eq!(Text::new("torque 3 mN m").as_string(), "torque 3 mN m");
        assert_eq!(Text::new("").as_string(), "");
        let long = "é".repeat(60); // 120 bytes
        let t = Text::new(&long).as_string();
        assert_eq!(t.len(), 96);
        assert!(t.chars().all(|c| c == 'é'));
    }

    #[test]
    fn a_request_names_one_axis_or_all() {
        assert!(names_axis(2, 2) && !names_axis(2, 1) && !names_axis(0, 1));
        assert!((0..AXES_MAX).all(|i| names_axis(AXIS_ALL, i)));
    }

    #[test]
    fn a_request_is_answered_on_the_axes_it_names() {
        let mut stages = [10_u64, 20, 30];
        let mut answers = Vec::new();
        let apply = |s: &mut u64| {
            *s += 1;
            AckMsg { seq: *s, ..Default::default() }
        };
        let sent = answer_on_axes(&mut stages, 1, apply, |a| {
            answers.push((a.axis, a.seq));
            Ok::<_, ()>(())
        });
        assert_eq!((sent, answers.as_slice(), stages), (Ok(()), &[(1, 21)][..], [10, 21, 30]));
        answers.clear();
        let _ = answer_on_axes(&mut stages, AXIS_ALL, apply, |a| {
            answers.push((a.axis, a.seq));
            Ok::<_, ()>(())
        });
        assert_eq!(answers, [(0, 11), (1, 22), (2, 31)]);
        assert_eq!(answer_on_axes(&mut stages, AXIS_ALL, apply, |_| Err("full")), Err("full"));
        assert_eq!(stages, [12, 22, 31], "stopped at the first failed send");
    }

    #[test]
    fn roles_map_to_numbers_and_bits() {
        for r in Role::ALL {
            assert_eq!(Role::from_u32(r as u32), Some(r));
        }
        assert_eq!(Role::from_u32(9), None);
        assert_eq!(Role::Controller.bit(), 8);
    }
}
