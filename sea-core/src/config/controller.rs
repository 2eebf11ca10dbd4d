//! `[controller]` and its baseline gain tables `[controller.pid]`,
//! `[controller.cascade]`, `[controller.vdob]` (written by `sea tune`).

use serde::{Deserialize, Serialize};

use super::checks::{below_nyquist, check, non_negative, positive};
use crate::limits::{self, BLEND_MAX_S, FIT_WINDOW_MAX_CYCLES, FIT_WINDOW_MIN_CYCLES, RATE_T_MAX};
use crate::ConfigError;

/// Which force controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Differential-flatness references + state feedback + second-order DOb.
    Dfdob,
    /// PID on spring torque with feed-forward.
    Pid,
    /// Cascade: outer force loop, inner motor-velocity loop.
    Cascade,
    /// Cascade with a disturbance observer on the motor-velocity loop.
    Vdob,
    /// Not a force controller: the scenario's value applied as motor torque
    /// (open loop), with a weak collocated PD that keeps the motor near where
    /// it started (`[controller.excite]`). The excitation of `sea identify`.
    Excite,
}

impl ControllerKind {
    /// Every kind, in report order (the index of a parameter request).
    pub const ALL: [ControllerKind; 5] = [Self::Dfdob, Self::Pid, Self::Cascade, Self::Vdob, Self::Excite];
    /// The force controllers (the dashboard cycles through these): every kind but `excite`.
    pub const FORCE: [ControllerKind; 4] = [Self::Dfdob, Self::Pid, Self::Cascade, Self::Vdob];

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dfdob => "dfdob",
            Self::Pid => "pid",
            Self::Cascade => "cascade",
            Self::Vdob => "vdob",
            Self::Excite => "excite",
        }
    }
}

/// How the disturbance estimate is extrapolated over cycles without one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Extrapolation {
    /// The observer's own model: `d + iT d' + (iT)^2/2 d''` (docs/design/control.md section 2).
    Derivatives,
    /// A least-squares line through the last `fit_window_cycles` estimates.
    Fit,
}

/// How the feedback gain K is designed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GainDesign {
    /// Ackermann on the continuous (A, B): eig(A - B K) = poles.
    Continuous,
    /// Ackermann on the zero-order-hold (Φ, Γ): eig(Φ - Γ K) = exp(poles T).
    Discrete,
}

/// Which state the controllers feed back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeedbackState {
    /// The observer's state estimate where it makes one (the ESO), else the measured state.
    Estimate,
    /// Always the measured state.
    Measured,
}

/// Controller settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Which controller runs.
    pub kind: ControllerKind,
    /// Closed-loop poles of `A - B K`, rad/s.
    pub poles_rad_s: [f64; 4],
    /// How K is computed from the poles.
    pub gain_design: GainDesign,
    /// Which state every controller feeds back.
    pub feedback_state: FeedbackState,
    /// Advance the DF feed-forward to the middle of the torque hold interval.
    pub zoh_compensation: bool,
    /// Output limit of every controller, N m.
    pub u_max_nm: f64,
    /// Without a prediction (observer late or lost) the estimate is
    /// extrapolated this many cycles, then the controller runs as a
    /// deflection controller (and blends back when estimates return).
    pub extrapolation_cycles: u32,
    /// How the estimate is extrapolated (also in the horizon for drive-io).
    pub extrapolation: Extrapolation,
    /// Estimates the `fit` extrapolation uses, cycles (2..=64).
    pub fit_window_cycles: u32,
    /// Beyond the budget, d1^ fades to zero over this time (and back in when estimates return), s.
    pub observer_loss_fade_s: f64,
    /// After a re-seed (torque back, restart) the reference blends from the measured force over this time, s.
    pub resume_blend_s: f64,
    /// PID baseline gains.
    pub pid: PidGains,
    /// Cascade baseline gains.
    pub cascade: CascadeGains,
    /// Velocity-loop DOb baseline gains.
    pub vdob: VdobGains,
    /// The excitation's centring loop.
    pub excite: ExciteGains,
}

impl ControllerConfig {
    /// Check the `controller.*` keys (the gain tables included) at sample
    /// period `period_s`, s: poles as [`limits::pole_ok`], windows and fades
    /// in range, gains finite and >= 0, filters below Nyquist.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        let pmax = limits::rate_max_rad_s(period_s);
        for (i, &p) in self.poles_rad_s.iter().enumerate() {
            let key = format!("controller.poles_rad_s[{i}]");
            check(&key, p, limits::pole_ok(p, period_s), &format!("< 0 and >= -{pmax} rad/s (|p| T <= {RATE_T_MAX})"))?;
        }
        positive("controller.u_max_nm", self.u_max_nm)?;
        let ex = self.extrapolation_cycles as f64;
        check("controller.extrapolation_cycles", ex, ex <= 1000.0, "an integer in 0..=1000")?;
        let w = self.fit_window_cycles;
        check(
            "controller.fit_window_cycles",
            f64::from(w),
            (FIT_WINDOW_MIN_CYCLES..=FIT_WINDOW_MAX_CYCLES).contains(&w),
            &format!("an integer in {FIT_WINDOW_MIN_CYCLES}..={FIT_WINDOW_MAX_CYCLES}"),
        )?;
        for (key, v) in [
            ("controller.observer_loss_fade_s", self.observer_loss_fade_s),
            ("controller.resume_blend_s", self.resume_blend_s),
        ] {
            check(key, v, limits::blend_ok(v), &format!(">= 0 and <= {BLEND_MAX_S} s"))?;
        }
        self.pid.validate(period_s)?;
        self.cascade.validate()?;
        self.vdob.validate(period_s)?;
        self.excite.validate(period_s)
    }
}

/// The centring PD of the `excite` controller: `u = r - kp (q1 - q1_start) - kd q1'`
/// with `kp = J w^2`, `kd = 2 J w` (critically damped on the nominal
/// `J = m1 + m2`). Collocated on the motor, so stable for any positive gains
/// whatever the true model: it needs no model to be right.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExciteGains {
    /// Bandwidth w of the centring loop, Hz (0 = none: open loop; keep it below the excitation's band).
    pub centering_hz: f64,
}

impl ExciteGains {
    /// Check `controller.excite.*` at sample period `period_s`, s: the bandwidth >= 0, below a tenth of Nyquist.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        let max = 0.1 * limits::nyquist_hz(period_s);
        let w = self.centering_hz;
        check("controller.excite.centering_hz", w, (0.0..=max).contains(&w), &format!(">= 0 and <= {max} Hz"))
    }
}

/// `u = F_des + kp e + ki ∫e + kd e'` with `e = F_des - F_spring`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain, N m per N m.
    pub kp: f64,
    /// Integral gain, 1/s.
    pub ki_per_s: f64,
    /// Derivative gain, s.
    pub kd_s: f64,
    /// Low-pass on the derivative, Hz.
    pub derivative_filter_hz: f64,
}

impl PidGains {
    /// Check `controller.pid.*` at sample period `period_s`, s: gains finite
    /// and >= 0, the derivative filter below Nyquist.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        non_negative("controller.pid.kp", self.kp)?;
        non_negative("controller.pid.ki_per_s", self.ki_per_s)?;
        non_negative("controller.pid.kd_s", self.kd_s)?;
        below_nyquist("controller.pid.derivative_filter_hz", self.derivative_filter_hz, period_s)
    }
}

/// Outer PI force loop giving a motor-velocity reference, inner PI velocity loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CascadeGains {
    /// Force error to velocity reference, rad/s per N m.
    pub force_kp_rad_per_nms: f64,
    /// Integrated force error to velocity reference, rad/s per N m s.
    pub force_ki_rad_per_nms2: f64,
    /// Velocity error to torque, N m s/rad.
    pub velocity_kp_nms_per_rad: f64,
    /// Integrated velocity error to torque, N m/rad.
    pub velocity_ki_nm_per_rad: f64,
}

impl CascadeGains {
    /// Check `controller.cascade.*`: every gain finite and >= 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        non_negative("controller.cascade.force_kp_rad_per_nms", self.force_kp_rad_per_nms)?;
        non_negative("controller.cascade.force_ki_rad_per_nms2", self.force_ki_rad_per_nms2)?;
        non_negative("controller.cascade.velocity_kp_nms_per_rad", self.velocity_kp_nms_per_rad)?;
        non_negative("controller.cascade.velocity_ki_nm_per_rad", self.velocity_ki_nm_per_rad)
    }
}

/// Outer PI force loop, inner P velocity loop made robust by a first-order
/// disturbance observer on the motor (the classical velocity-loop DOb).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdobGains {
    /// Force error to velocity reference, rad/s per N m.
    pub force_kp_rad_per_nms: f64,
    /// Integrated force error to velocity reference, rad/s per N m s.
    pub force_ki_rad_per_nms2: f64,
    /// Velocity-loop bandwidth (u = m1 w (w_ref - q1')), rad/s.
    pub velocity_bandwidth_rad_s: f64,
    /// Bandwidth of the motor-side DOb's Q filter, rad/s.
    pub dob_bandwidth_rad_s: f64,
}

impl VdobGains {
    /// Check `controller.vdob.*` at sample period `period_s`, s: gains finite
    /// and >= 0, both bandwidths at most [`limits::rate_max_rad_s`] (the DOb's also > 0).
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        non_negative("controller.vdob.force_kp_rad_per_nms", self.force_kp_rad_per_nms)?;
        non_negative("controller.vdob.force_ki_rad_per_nms2", self.force_ki_rad_per_nms2)?;
        let wmax = limits::rate_max_rad_s(period_s);
        let vb = self.velocity_bandwidth_rad_s;
        check(
            "controller.vdob.velocity_bandwidth_rad_s",
            vb,
            vb >= 0.0 && vb <= wmax,
            &format!(">= 0 and <= {wmax} rad/s"),
        )?;
        let db = self.dob_bandwidth_rad_s;
        check("controller.vdob.dob_bandwidth_rad_s", db, db > 0.0 && db <= wmax, &format!("> 0 and <= {wmax} rad/s"))
    }
}
