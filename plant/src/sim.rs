//! The simulated two-mass SEA: RK4 with substeps between samples (a whole
//! period in closed form where the dynamics are affine, [`crate::piecewise`]), true
//! parameters independent of the nominal ones, Coulomb/Stribeck friction on
//! the motor, optional backlash, torque saturation and link-side contact.

use nalgebra::Vector4;
use sea_core::config::{EnvironmentConfig, EnvironmentKind, PlantConfig};
use sea_core::{NominalModel, State};

use crate::piecewise::{AffineShape, Pieces};
use crate::sensing::Sensors;

/// A fault the plant saw in its input; the plant stays safe (zero torque).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantFault {
    /// A torque command was NaN or infinite and was replaced by zero.
    NonFiniteTorque,
}

/// What the plant actually applied over one period.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Applied {
    /// Torque applied, N m (after saturation; zero for a rejected command).
    pub u_nm: f64,
    /// The command exceeded the torque saturation.
    pub clipped: bool,
    /// The command was not finite and zero torque was applied instead.
    pub rejected: bool,
}

/// Right-hand side of the true dynamics (all the physics in one place).
#[derive(Debug, Clone)]
struct Dynamics {
    model: NominalModel,
    coulomb_nm: f64,
    stribeck_extra_nm: f64,
    stribeck_velocity_rad_s: f64,
    smoothing_rad_s: f64,
    half_backlash_rad: f64,
    environment: EnvironmentConfig,
    inv_m1: f64,
    inv_m2: f64,
}

impl Dynamics {
    #[inline]
    /// Spring torque for a deflection `q1 - q2` (dead band for backlash), N m.
    fn spring_nm(&self, deflection_rad: f64) -> f64 {
        let b = self.half_backlash_rad;
        let effective = if deflection_rad > b {
            deflection_rad - b
        } else if deflection_rad < -b {
            deflection_rad + b
        } else {
            0.0
        };
        self.model.k_nm_per_rad * effective
    }

    /// Motor friction beyond the viscous part, N m.
    #[inline]
    fn friction_nm(&self, v: f64) -> f64 {
        if self.coulomb_nm == 0.0 && self.stribeck_extra_nm == 0.0 {
            return 0.0;
        }
        let mut level = self.coulomb_nm;
        if self.stribeck_extra_nm != 0.0 {
            let r = v / self.stribeck_velocity_rad_s;
            level += self.stribeck_extra_nm * (-r * r).exp();
        }
        level * (v / self.smoothing_rad_s).tanh()
    }

    /// Environment reaction torque on the link (>= 0 pushes toward -q2), N m.
    #[inline]
    fn environment_nm(&self, q2: f64, dq2: f64) -> f64 {
        let e = &self.environment;
        if e.kind == EnvironmentKind::Free {
            return 0.0;
        }
        let pad = |at: f64, k: f64, c: f64| {
            let pen = q2 - at;
            if pen > 0.0 {
                (k * pen + c * dq2).max(0.0)
            } else {
                0.0
            }
        };
        pad(e.sponge_q2_rad, e.sponge_stiffness_nm_per_rad, e.sponge_damping_nms_per_rad)
            + pad(e.metal_q2_rad, e.metal_stiffness_nm_per_rad, e.metal_damping_nms_per_rad)
    }

    /// The affine pieces of these dynamics, if they have no friction (the
    /// only part that is not piecewise affine).
    fn affine_shape(&self) -> Option<AffineShape> {
        if self.coulomb_nm != 0.0 || self.stribeck_extra_nm != 0.0 {
            return None;
        }
        let e = &self.environment;
        let pads = (e.kind != EnvironmentKind::Free).then_some([
            (e.sponge_q2_rad, e.sponge_stiffness_nm_per_rad, e.sponge_damping_nms_per_rad),
            (e.metal_q2_rad, e.metal_stiffness_nm_per_rad, e.metal_damping_nms_per_rad),
        ]);
        Some(AffineShape {
            k_nm_per_rad: self.model.k_nm_per_rad,
            half_backlash_rad: self.half_backlash_rad,
            b1_nms_per_rad: self.model.b1_nms_per_rad,
            b2_nms_per_rad: self.model.b2_nms_per_rad,
            inv_m1: self.inv_m1,
            inv_m2: self.inv_m2,
            pads,
        })
    }

    #[inline]
    fn derivative(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
        let m = &self.model;
        let f = self.spring_nm(x[0] - x[2]);
        let motor = u - f - m.b1_nms_per_rad * x[1] - self.friction_nm(x[1]);
        let link = f - m.b2_nms_per_rad * x[3] - self.environment_nm(x[2], x[3]);
        [x[1], motor * self.inv_m1, x[3], link * self.inv_m2]
    }
}

/// The simulated plant with its sensors.
#[derive(Debug, Clone)]
pub struct SimPlant {
    dynamics: Dynamics,
    sensors: Sensors,
    period_s: f64,
    substeps: u32,
    tau_max_nm: f64,
    x: Vector4<f64>,
    time_s: f64,
    fault: Option<PlantFault>,
    /// The closed-form substeps where the dynamics are affine (no friction).
    pieces: Option<Pieces>,
}

impl SimPlant {
    /// A plant at rest at the origin, sampled every `period_s`.
    pub fn new(config: &PlantConfig, period_s: f64) -> Self {
        let dynamics = Dynamics {
            model: config.model,
            coulomb_nm: config.coulomb_nm,
            stribeck_extra_nm: config.breakaway_nm - config.coulomb_nm,
            stribeck_velocity_rad_s: config.stribeck_velocity_rad_s,
            smoothing_rad_s: config.friction_smoothing_rad_s,
            half_backlash_rad: 0.5 * config.backlash_rad,
            environment: config.environment.clone(),
            inv_m1: 1.0 / config.model.m1_kgm2,
            inv_m2: 1.0 / config.model.m2_kgm2,
        };
        let substeps = config.substeps.max(1);
        let pieces = dynamics.affine_shape().map(|shape| Pieces::new(shape, period_s, substeps));
        Self {
            dynamics,
            sensors: Sensors::new(&config.encoder, period_s),
            period_s,
            substeps,
            tau_max_nm: config.tau_max_nm,
            x: Vector4::zeros(),
            time_s: 0.0,
            fault: None,
            pieces,
        }
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The true state (not what the sensors report).
    pub fn true_state(&self) -> State {
        State::from_vector(&self.x)
    }

    /// True spring torque, N m.
    pub fn spring_torque_nm(&self) -> f64 {
        self.dynamics.spring_nm(self.x[0] - self.x[2])
    }

    /// True environment (contact) torque on the link, N m.
    pub fn contact_torque_nm(&self) -> f64 {
        self.dynamics.environment_nm(self.x[2], self.x[3])
    }

    /// The first input fault seen, if any (latched).
    pub fn fault(&self) -> Option<PlantFault> {
        self.fault
    }

    /// Sample the sensors now.
    pub fn measure(&mut self) -> State {
        self.sensors.measure(&State::from_vector(&self.x))
    }

    /// Apply `u_nm` for one period (saturated; a non-finite command applies
    /// zero torque and latches [`PlantFault::NonFiniteTorque`]).
    pub fn step(&mut self, u_nm: f64) -> Applied {
        self.step_split(u_nm, u_nm, 0.0)
    }

    /// Apply `before_nm` for the first `fraction` of the period and `after_nm`
    /// for the rest (a command that arrived part-way through the period).
    pub fn step_split(&mut self, before_nm: f64, after_nm: f64, fraction: f64) -> Applied {
        let before = self.sanitise(before_nm);
        let after = self.sanitise(after_nm);
        let fraction = if fraction.is_finite() { fraction.clamp(0.0, 1.0) } else { 0.0 };
        let n = self.substeps;
        let switch = fraction * n as f64;
        // One torque for the whole period: in closed form where that is the same RK4.
        let whole = if switch <= 0.0 { Some(after.u_nm) } else { (switch >= n as f64).then_some(before.u_nm) };
        match whole.zip(self.pieces.as_ref()).and_then(|(u, p)| p.period(&self.x.into(), u)) {
            Some(next) => self.x = next.into(),
            None => self.rk4_substeps(before.u_nm, after.u_nm, switch),
        }
        self.time_s += self.period_s;
        Applied {
            // The period's average torque (what a zero-order-hold model of it sees).
            u_nm: fraction * before.u_nm + (1.0 - fraction) * after.u_nm,
            clipped: before.clipped || after.clipped,
            rejected: before.rejected || after.rejected,
        }
    }

    /// The period's RK4 substeps: `before_nm` up to `switch` substeps in, `after_nm` from there.
    fn rk4_substeps(&mut self, before_nm: f64, after_nm: f64, switch: f64) {
        let n = self.substeps;
        let h = self.period_s / n as f64;
        for i in 0..n {
            let i = i as f64;
            if i + 1.0 <= switch {
                self.rk4(before_nm, h);
            } else if i >= switch {
                self.rk4(after_nm, h);
            } else {
                let first = (switch - i) * h;
                self.rk4(before_nm, first);
                self.rk4(after_nm, h - first);
            }
        }
    }

    fn sanitise(&mut self, u_nm: f64) -> Applied {
        if !u_nm.is_finite() {
            self.fault.get_or_insert(PlantFault::NonFiniteTorque);
            return Applied { u_nm: 0.0, clipped: false, rejected: true };
        }
        let u = u_nm.clamp(-self.tau_max_nm, self.tau_max_nm);
        Applied { u_nm: u, clipped: u != u_nm, rejected: false }
    }

    #[inline]
    fn rk4(&mut self, u: f64, h: f64) {
        let d = &self.dynamics;
        let x: [f64; 4] = self.x.into();
        let along = |k: &[f64; 4], s: f64| [x[0] + s * k[0], x[1] + s * k[1], x[2] + s * k[2], x[3] + s * k[3]];
        let k1 = d.derivative(&x, u);
        let k2 = d.derivative(&along(&k1, 0.5 * h), u);
        let k3 = d.derivative(&along(&k2, 0.5 * h), u);
        let k4 = d.derivative(&along(&k3, h), u);
        let w = h / 6.0;
        self.x = Vector4::from_fn(|i, _| x[i] + w * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::Config;

    fn free_plant() -> (Config, SimPlant) {
        let mut c = Config::default();
        c.plant.environment.kind = EnvironmentKind::Free;
        let p = SimPlant::new(&c.plant, c.timing.sample_period_s);
        (c, p)
    }

    #[test]
    fn linear_plant_matches_the_exact_sampled_model() {
        let (c, mut plant) = free_plant();
        let (phi, gamma) = sea_core::poles::zoh_model(&c.plant.model, c.timing.sample_period_s);
        let mut x = Vector4::zeros();
        for k in 0..400 {
            let u = 2e-3 * (k as f64 * 0.05).sin();
            plant.step(u);
            x = phi * x + gamma * u;
        }
        let err = (plant.true_state().vector() - x).norm() / x.norm();
        assert!(err < 1e-6, "relative error {err}");
    }

    #[test]
    fn saturation_and_non_finite_commands() {
        let (c, mut plant) = free_plant();
        let a = plant.step(1.0);
        assert_eq!(a.u_nm, c.plant.tau_max_nm);
        assert!(a.clipped);
        let before = plant.true_state();
        let a = plant.step(f64::NAN);
        assert!(a.rejected && a.u_nm == 0.0);
        assert_eq!(plant.fault(), Some(PlantFault::NonFiniteTorque));
        assert!(plant.true_state().is_finite());
        assert_ne!(plant.true_state(), before, "the plant keeps moving under zero torque");
    }

    #[test]
    fn contact_holds_the_link_and_energy_is_bounded() {
        let c = Config::default();
        let mut plant = SimPlant::new(&c.plant, c.timing.sample_period_s);
        for _ in 0..4000 {
            plant.step(0.015);
        }
        // 15 mN m pushes through the sponge onto the metal stop and stays there.
        let q2 = plant.true_state().q2_rad;
        let e = &c.plant.environment;
        assert!(q2 > e.metal_q2_rad && q2 < e.metal_q2_rad + 0.01, "q2 {q2}");
        assert!((plant.contact_torque_nm() - 0.015).abs() < 1e-4, "{}", plant.contact_torque_nm());
    }

    #[test]
    fn coulomb_friction_holds_the_motor_below_breakaway() {
        let mut c = Config::default();
        c.plant.coulomb_nm = 1e-3;
        c.plant.breakaway_nm = 1.5e-3;
        let mut plant = SimPlant::new(&c.plant, c.timing.sample_period_s);
        for _ in 0..200 {
            plant.step(0.5e-3);
        }
        // Regularised stiction creeps at about eps * atanh(u / level) = 0.02 * 0.35 rad/s.
        assert!(plant.true_state().dq1_rad_s.abs() < 0.01, "{}", plant.true_state().dq1_rad_s);
        let stuck_at = plant.true_state().q1_rad;
        // Above breakaway it moves, until the spring carries what friction does not.
        for _ in 0..400 {
            plant.step(3e-3);
        }
        assert!(plant.true_state().q1_rad - stuck_at > 0.01, "{:?}", plant.true_state());
        assert!(plant.spring_torque_nm() > 1.4e-3, "{}", plant.spring_torque_nm());
    }

    /// A torque profile that presses into the sponge, onto the metal stop,
    /// lets go, pulls away and comes back: every switch crossed many times.
    fn pressing(k: usize) -> f64 {
        let t = k as f64 * 5e-4;
        let slow = 0.012 * (2.0 * std::f64::consts::PI * 1.5 * t).sin() + 0.006;
        let buzz = 0.004 * (2.0 * std::f64::consts::PI * 37.0 * t).sin();
        slow + buzz
    }

    fn closed_form_against_rk4(plant: &PlantConfig, closed_at_least: usize) {
        let period = 5e-4;
        let mut fast = SimPlant::new(plant, period);
        let mut rk4 = SimPlant::new(plant, period);
        assert!(fast.pieces.is_some(), "this plant is piecewise affine");
        rk4.pieces = None;
        let (mut closed, mut contacts) = (0, 0);
        for k in 0..8000 {
            let before = fast.x;
            fast.step(pressing(k));
            rk4.step(pressing(k));
            let one_rk4 = {
                let mut p = fast.clone();
                p.x = before;
                p.pieces = None;
                p.step(pressing(k));
                p.x
            };
            closed += usize::from(fast.pieces.as_ref().and_then(|p| p.period(&before.into(), pressing(k))).is_some());
            contacts += usize::from(fast.contact_torque_nm() > 0.0);
            // Each period is RK4's up to rounding ...
            let scale = before.abs().max() + 1.0;
            assert!((fast.x - one_rk4).abs().max() < 1e-13 * scale, "period {k}: {:?} vs {:?}", fast.x, one_rk4);
        }
        // ... and so is the whole run.
        let err = (fast.x - rk4.x).abs().max();
        assert!(err < 1e-9, "{err}: {:?} vs {:?}", fast.x, rk4.x);
        assert!(closed >= closed_at_least, "the closed form ran in {closed} of 8000 periods");
        assert!(contacts > 1000 && contacts < 7000, "in contact {contacts} of 8000");
    }

    #[test]
    fn closed_form_periods_are_rk4_through_every_contact() {
        let c = Config::default();
        closed_form_against_rk4(&c.plant, 5000);
    }

    #[test]
    fn closed_form_periods_are_rk4_through_backlash() {
        let mut c = Config::default();
        c.plant.backlash_rad = 0.01;
        closed_form_against_rk4(&c.plant, 3000);
    }

    #[test]
    fn a_stop_too_stiff_for_the_margin_is_rk4() {
        // 606 N m/rad turns the link on the stop 0.77 rad a substep (RK4 is
        // stable) and about a whole swing a period: the link can bounce off
        // inside one period between ends that look alike (found by review).
        // Such a piece is never taken in closed form (`piecewise` tests).
        let mut c = Config::default();
        c.plant.environment.metal_stiffness_nm_per_rad = 606.0;
        let mut fast = SimPlant::new(&c.plant, 5e-4);
        let pressed = c.plant.environment.metal_q2_rad + 1e-3;
        fast.x = Vector4::new(pressed, 0.0, pressed, 0.0);
        assert!(fast.pieces.as_ref().and_then(|p| p.period(&fast.x.into(), 0.0)).is_none());
        let mut rk4 = fast.clone();
        rk4.pieces = None;
        for _ in 0..20 {
            fast.step(0.0);
            rk4.step(0.0);
            assert!((fast.x - rk4.x).abs().max() < 1e-12 * (rk4.x.abs().max() + 1.0), "{:?} vs {:?}", fast.x, rk4.x);
        }
    }

    #[test]
    fn friction_is_always_rk4() {
        let mut c = Config::default();
        c.plant.coulomb_nm = 1e-3;
        c.plant.breakaway_nm = 1e-3;
        assert!(SimPlant::new(&c.plant, 5e-4).pieces.is_none());
    }

    #[test]
    fn split_step_equals_two_half_periods() {
        let (c, mut a) = free_plant();
        a.step_split(1e-3, 3e-3, 0.5);
        let mut half = c.plant.clone();
        half.substeps = c.plant.substeps / 2;
        let mut p = SimPlant::new(&half, c.timing.sample_period_s / 2.0);
        p.step(1e-3);
        p.step(3e-3);
        let err = (a.true_state().vector() - p.true_state().vector()).norm();
        assert!(err < 1e-12, "{err}");
    }
}
