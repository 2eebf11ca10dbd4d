//! Baseline force controllers the proposed one is compared with. All use the
//! same sensing (measured state), the same nominal model for scaling and
//! feed-forward, and the same output limit with conditional-integration
//! anti-windup. Their gains come from `sea tune` (config/baselines.toml).

use sea_core::config::{CascadeGains, PidGains, VdobGains};
use sea_core::filter::LowPass;
use sea_core::{NominalModel, State};

use crate::{check_input, limit, ControlError, ControlInput, ControlOutput, ForceController};

/// Measured spring torque `k (q1 - q2)` and its rate `k (q1' - q2')`.
fn spring(model: &NominalModel, x: &State) -> (f64, f64) {
    let k = model.k_nm_per_rad;
    (k * (x.q1_rad - x.q2_rad), k * (x.dq1_rad_s - x.dq2_rad_s))
}

/// Output of a baseline: no flat output, the reference state is the measured one.
fn output(x: &State, u_nm: f64, saturated: bool) -> ControlOutput {
    ControlOutput { u_nm, y_rad: x.q2_rad, x_ref: [x.q1_rad, x.dq1_rad_s, x.q2_rad, x.dq2_rad_s], saturated }
}

/// An integrator that stops integrating while the output it feeds is clipped
/// in the direction the error pushes (conditional-integration anti-windup).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Integrator {
    value: f64,
}

impl Integrator {
    /// Integrate `e` over `dt` and return the candidate value.
    fn candidate(&self, e: f64, dt: f64) -> f64 {
        self.value + e * dt
    }

    /// Keep the candidate unless the output was clipped with `e` pushing further out.
    fn commit(&mut self, candidate: f64, e: f64, u_unclipped: f64, saturated: bool) {
        if !(saturated && e * u_unclipped > 0.0) {
            self.value = candidate;
        }
    }
}

/// The outer PI force loop of the cascade baselines: a motor-velocity
/// reference `q2' + F_des'/k + kp e + ki ∫e` (the first two terms are the
/// velocity the spring deflection needs), with anti-windup on the integral.
#[derive(Debug, Clone, Copy)]
struct ForceLoop {
    kp: f64,
    ki: f64,
    integral: Integrator,
}

/// One evaluation of [`ForceLoop`]: the reference and what commit needs.
struct ForceLoopStep {
    w_ref: f64,
    error: f64,
    candidate: f64,
}

impl ForceLoop {
    fn new(kp: f64, ki: f64) -> Self {
        Self { kp, ki, integral: Integrator::default() }
    }

    fn reference(&self, model: &NominalModel, input: &ControlInput, dt: f64) -> ForceLoopStep {
        let (r, x) = (&input.reference, &input.x);
        let error = r.f_nm - spring(model, x).0;
        let candidate = self.integral.candidate(error, dt);
        let w_ref = x.dq2_rad_s + r.df_nm_s / model.k_nm_per_rad + self.kp * error + self.ki * candidate;
        ForceLoopStep { w_ref, error, candidate }
    }

    fn commit(&mut self, s: &ForceLoopStep, u_unclipped: f64, saturated: bool) {
        self.integral.commit(s.candidate, s.error, u_unclipped, saturated);
    }
}

/// PID on the spring torque with torque feed-forward:
/// `u = F_des + kp e + ki ∫e + kd LPF(e')`, `e = F_des - k (q1 - q2)`.
#[derive(Debug, Clone)]
pub struct Pid {
    model: NominalModel,
    gains: PidGains,
    period_s: f64,
    u_max_nm: f64,
    integral: Integrator,
    derivative: LowPass,
}

impl Pid {
    /// A PID baseline at `period_s`.
    pub fn new(model: &NominalModel, period_s: f64, gains: PidGains, u_max_nm: f64) -> Self {
        Self {
            model: *model,
            gains,
            period_s,
            u_max_nm,
            integral: Integrator::default(),
            derivative: LowPass::new(gains.derivative_filter_hz, period_s),
        }
    }
}

impl ForceController for Pid {
    fn reset(&mut self, _x: &State) {
        self.integral = Integrator::default();
        self.derivative.reset(0.0);
    }

    fn step(&mut self, input: &ControlInput) -> Result<ControlOutput, ControlError> {
        check_input(input)?;
        let r = &input.reference;
        let (f, df) = spring(&self.model, &input.x);
        let e = r.f_nm - f;
        let e_dot = self.derivative.step(r.df_nm_s - df);
        let g = &self.gains;
        let i = self.integral.candidate(e, self.period_s);
        let raw = r.f_nm + g.kp * e + g.ki_per_s * i + g.kd_s * e_dot;
        let (u, sat) = limit(raw, self.u_max_nm);
        self.integral.commit(i, e, raw, sat);
        Ok(output(&input.x, u, sat))
    }
}

/// Outer PI force loop giving a motor-velocity reference (with the velocity
/// feed-forward `q2' + F_des'/k` that the spring needs), inner PI velocity loop
/// with torque feed-forward `F_des`.
#[derive(Debug, Clone)]
pub struct Cascade {
    model: NominalModel,
    gains: CascadeGains,
    period_s: f64,
    u_max_nm: f64,
    force_loop: ForceLoop,
    velocity_integral: Integrator,
}

impl Cascade {
    /// A cascade baseline at `period_s`.
    pub fn new(model: &NominalModel, period_s: f64, gains: CascadeGains, u_max_nm: f64) -> Self {
        Self {
            model: *model,
            gains,
            period_s,
            u_max_nm,
            force_loop: ForceLoop::new(gains.force_kp_rad_per_nms, gains.force_ki_rad_per_nms2),
            velocity_integral: Integrator::default(),
        }
    }
}

impl ForceController for Cascade {
    fn reset(&mut self, _x: &State) {
        self.force_loop.integral = Integrator::default();
        self.velocity_integral = Integrator::default();
    }

    fn step(&mut self, input: &ControlInput) -> Result<ControlOutput, ControlError> {
        check_input(input)?;
        let (x, g) = (&input.x, &self.gains);
        let outer = self.force_loop.reference(&self.model, input, self.period_s);
        let ev = outer.w_ref - x.dq1_rad_s;
        let vi = self.velocity_integral.candidate(ev, self.period_s);
        let raw = input.reference.f_nm + g.velocity_kp_nms_per_rad * ev + g.velocity_ki_nm_per_rad * vi;
        let (u, sat) = limit(raw, self.u_max_nm);
        self.force_loop.commit(&outer, raw, sat);
        self.velocity_integral.commit(vi, ev, raw, sat);
        Ok(output(x, u, sat))
    }
}

/// Outer PI force loop, inner proportional velocity loop `m1 wv (w_ref - q1')`
/// made robust by the classical first-order motor DOb
/// `τ^ = Q(s) [u - (m1 s + b1) q1']`, `Q = gd/(s + gd)`, implemented without
/// differentiation as `LPF(u + (m1 gd - b1) q1') - m1 gd q1'`. The estimate
/// contains the spring torque, so no torque feed-forward is needed.
#[derive(Debug, Clone)]
pub struct VelocityDob {
    model: NominalModel,
    gains: VdobGains,
    period_s: f64,
    u_max_nm: f64,
    force_loop: ForceLoop,
    q_filter: LowPass,
    u_prev: f64,
}

impl VelocityDob {
    /// A velocity-loop-DOb baseline at `period_s`.
    pub fn new(model: &NominalModel, period_s: f64, gains: VdobGains, u_max_nm: f64) -> Self {
        let q_hz = gains.dob_bandwidth_rad_s / (2.0 * std::f64::consts::PI);
        Self {
            model: *model,
            gains,
            period_s,
            u_max_nm,
            force_loop: ForceLoop::new(gains.force_kp_rad_per_nms, gains.force_ki_rad_per_nms2),
            q_filter: LowPass::new(q_hz, period_s),
            u_prev: 0.0,
        }
    }
}

impl ForceController for VelocityDob {
    fn reset(&mut self, x: &State) {
        self.force_loop.integral = Integrator::default();
        // Seed the Q filter so that the load estimate starts at the measured spring torque.
        let (f, _) = spring(&self.model, x);
        let a = self.model.m1_kgm2 * self.gains.dob_bandwidth_rad_s;
        self.q_filter.reset(f + a * x.dq1_rad_s);
        self.u_prev = f;
    }

    fn step(&mut self, input: &ControlInput) -> Result<ControlOutput, ControlError> {
        check_input(input)?;
        let (x, g, m) = (&input.x, &self.gains, &self.model);
        let outer = self.force_loop.reference(m, input, self.period_s);
        let a = m.m1_kgm2 * g.dob_bandwidth_rad_s;
        let load = self.q_filter.step(self.u_prev + (a - m.b1_nms_per_rad) * x.dq1_rad_s) - a * x.dq1_rad_s;
        let raw = m.m1_kgm2 * g.velocity_bandwidth_rad_s * (outer.w_ref - x.dq1_rad_s) + load;
        let (u, sat) = limit(raw, self.u_max_nm);
        self.force_loop.commit(&outer, raw, sat);
        self.u_prev = u;
        Ok(output(x, u, sat))
    }
}
