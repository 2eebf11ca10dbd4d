//! Differential-flatness reference generation + state feedback (docs/design/control.md sections 3-4).

use nalgebra::{DMatrix, Matrix2, RowVector4, Vector2, Vector4};
use sea_core::config::GainDesign;
use sea_core::discretize::sample;
use sea_core::model::DisturbanceTorques;
use sea_core::poles::{continuous_gains, discrete_gains};
use sea_core::{ForceRef, ModelError, NominalModel, State};

use crate::{check_input, limit, ControlError, ControlInput, ControlOutput, ForceController};

/// Largest share of `u_max_nm` the feed-forward spends on following the
/// link's acceleration (`m1 |y''|`); beyond it the spring absorbs (impacts).
pub const FOLLOW_SHARE: f64 = 0.5;

/// The proposed controller. The flat output is the link angle `y = q2`; its
/// desired trajectory comes from the force goal and the estimated link-side
/// disturbance, `m2 y'' + b2 y' = F_des - d2^`, integrated online (exactly,
/// with the right-hand side varying linearly over a sample as its derivative
/// says). References and the feed-forward follow in continuous time:
///
/// `x_ref = [y + F/k, y' + F'/k, y, y']`,
/// `u_ref = m1 (y'' + F''/k) + b1 (y' + F'/k) + F + d1^`,
/// `u = u_ref - K (x - x_ref)`.
#[derive(Debug, Clone)]
pub struct DfDob {
    model: NominalModel,
    gain: RowVector4<f64>,
    period_s: f64,
    u_max_nm: f64,
    /// Flat output and its derivative `[y, y']`.
    flat: Vector2<f64>,
    /// Evaluate the feed-forward at the middle of the hold interval.
    zoh_compensation: bool,
    /// `F''` of the previous sample (for `F'''` by difference), None right after a reset.
    ddf_prev: Option<f64>,
    phi: Matrix2<f64>,
    gamma_hold: Vector2<f64>,
    gamma_ramp: Vector2<f64>,
}

impl DfDob {
    /// A controller for `model` at `period_s` with closed-loop `poles_rad_s`.
    pub fn new(
        model: &NominalModel,
        period_s: f64,
        poles_rad_s: &[f64; 4],
        design: GainDesign,
        u_max_nm: f64,
        zoh_compensation: bool,
    ) -> Result<Self, ModelError> {
        let gain = match design {
            GainDesign::Continuous => continuous_gains(model, poles_rad_s)?,
            GainDesign::Discrete => discrete_gains(model, poles_rad_s, period_s)?,
        };
        let (m2, b2) = (model.m2_kgm2, model.b2_nms_per_rad);
        let f = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, -b2 / m2]);
        let g = DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / m2]);
        let s = sample(&f, &g, period_s);
        Ok(Self {
            model: *model,
            gain,
            period_s,
            u_max_nm,
            flat: Vector2::zeros(),
            zoh_compensation,
            ddf_prev: None,
            phi: Matrix2::from_column_slice(s.phi.as_slice()),
            gamma_hold: Vector2::from_column_slice(s.gamma_hold.as_slice()),
            gamma_ramp: Vector2::from_column_slice(s.gamma_ramp.as_slice()),
        })
    }

    /// The feedback gain K (state order q1, q1', q2, q2').
    pub fn gain(&self) -> RowVector4<f64> {
        self.gain
    }

    /// Change the closed-loop poles between steps (continuous design).
    pub fn set_poles(&mut self, poles_rad_s: &[f64; 4], design: GainDesign) -> Result<(), ModelError> {
        self.gain = match design {
            GainDesign::Continuous => continuous_gains(&self.model, poles_rad_s)?,
            GainDesign::Discrete => discrete_gains(&self.model, poles_rad_s, self.period_s)?,
        };
        Ok(())
    }
}

/// References of one sample from the flat output and the force goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatReferences {
    /// `x_ref = [q1_ref, q1_ref', q2_ref, q2_ref']`.
    pub x_ref: Vector4<f64>,
    /// Feed-forward torque `u_ref`, N m.
    pub u_ref_nm: f64,
    /// `y''`, rad/s^2.
    pub y_ddot: f64,
}

impl DfDob {
    /// The differential-flatness map at one instant: from `y, y'`, the force
    /// goal `F, F', F''` and the disturbances `d1^, d2^` to `x_ref` and `u_ref`.
    pub fn references(model: &NominalModel, y: f64, y_dot: f64, f: [f64; 3], d1: f64, d2: f64) -> FlatReferences {
        let (m1, m2, k) = (model.m1_kgm2, model.m2_kgm2, model.k_nm_per_rad);
        let (b1, b2) = (model.b1_nms_per_rad, model.b2_nms_per_rad);
        let y_ddot = (f[0] - d2 - b2 * y_dot) / m2;
        let x_ref = Vector4::new(y + f[0] / k, y_dot + f[1] / k, y, y_dot);
        let u_ref_nm = m1 * (y_ddot + f[2] / k) + b1 * (y_dot + f[1] / k) + f[0] + d1;
        FlatReferences { x_ref, u_ref_nm, y_ddot }
    }
}

impl DfDob {
    /// `(T/2) u_nom'`: the drive holds u over the whole period, so the
    /// feed-forward is advanced to the middle of the hold, removing the
    /// first-order (half-sample delay) error of the zero-order hold.
    /// `u_nom = m1 (y'' + F''/k) + b1 (y' + F'/k) + F` (d1^ is not advanced:
    /// its derivative is the noisiest estimate). `F'''` comes from the
    /// difference with the previous sample's `F''` (`ddf_prev`).
    fn hold_lead(&self, refs: &FlatReferences, r: &ForceRef, d: &DisturbanceTorques, ddf_prev: Option<f64>) -> f64 {
        if !self.zoh_compensation {
            return 0.0;
        }
        let m = &self.model;
        let (m1, m2, k) = (m.m1_kgm2, m.m2_kgm2, m.k_nm_per_rad);
        let (b1, b2) = (m.b1_nms_per_rad, m.b2_nms_per_rad);
        let dddf = ddf_prev.map_or(0.0, |p| (r.ddf_nm_s2 - p) / self.period_s);
        let y_dddot = (r.df_nm_s - d.d2_dot_nm_s - b2 * refs.y_ddot) / m2;
        let u_dot = m1 * (y_dddot + dddf / k) + b1 * (refs.y_ddot + r.ddf_nm_s2 / k) + r.df_nm_s;
        0.5 * self.period_s * u_dot
    }

    /// The flat output one sample on: `m2 y'' + b2 y' = c(t)` with `c` starting
    /// at `c0` and rising at `slope` over the sample.
    fn advance(&self, flat: &Vector2<f64>, c0: f64, slope: f64) -> Vector2<f64> {
        self.phi * flat + self.gamma_hold * c0 + self.gamma_ramp * (slope * self.period_s)
    }

    /// The deflection law the controller runs without estimates (flat output
    /// re-anchored on the measured link, d2 the quasi-static link balance
    /// `k (q1 - q2) - b2 q2'`; no hold lead), written as `u = u_ff - G x` for
    /// force goal `r` and collocated disturbance `d1_nm`: linear in the
    /// measured state, so drive-io can run it for cycles ahead without the
    /// controller. Returns `(G, u_ff)`.
    ///
    /// With `a = m1 k / m2` and `K = [K0, K1, K2, K3]`:
    /// `G = [a + K0, K1, -(a + K0), -(b1 + K1)]`,
    /// `u_ff = (m1/m2) F + m1 F''/k + b1 F'/k + F + d1 + K0 F/k + K1 F'/k`.
    pub fn deflection_law(&self, r: &ForceRef, d1_nm: f64) -> ([f64; 4], f64) {
        let m = &self.model;
        let (m1, m2, k, b1) = (m.m1_kgm2, m.m2_kgm2, m.k_nm_per_rad, m.b1_nms_per_rad);
        let (k0, k1) = (self.gain[0], self.gain[1]);
        let a = m1 * k / m2;
        let g = [a + k0, k1, -(a + k0), -(b1 + k1)];
        let u_ff = m1 / m2 * r.f_nm
            + m1 * r.ddf_nm_s2 / k
            + b1 * r.df_nm_s / k
            + r.f_nm
            + d1_nm
            + k0 * r.f_nm / k
            + k1 * r.df_nm_s / k;
        (g, u_ff)
    }
}

impl ForceController for DfDob {
    fn reset(&mut self, x: &State) {
        self.flat = Vector2::new(x.q2_rad, x.dq2_rad_s);
        self.ddf_prev = None;
    }

    fn step(&mut self, input: &ControlInput) -> Result<ControlOutput, ControlError> {
        check_input(input)?;
        let d = input.disturbance.unwrap_or_default();
        let r = &input.reference;
        let (y, y_dot) = (self.flat[0], self.flat[1]);
        let mut refs = Self::references(&self.model, y, y_dot, [r.f_nm, r.df_nm_s, r.ddf_nm_s2], d.d1_nm, d.d2_nm);
        // An impact (the link stopped by a stiff contact within a millisecond)
        // asks the motor to follow the link's deceleration, and its bounce,
        // with more torque than the drive has: the feed-forward spends at most
        // FOLLOW_SHARE of the torque limit on the link's acceleration, the
        // spring takes the rest of the shock.
        let follow = FOLLOW_SHARE * self.u_max_nm / self.model.m1_kgm2;
        let y_ddot = refs.y_ddot.clamp(-follow, follow);
        let following = y_ddot == refs.y_ddot;
        refs.u_ref_nm += self.model.m1_kgm2 * (y_ddot - refs.y_ddot);
        refs.y_ddot = y_ddot;
        let e = input.x.vector() - refs.x_ref;
        let ddf_prev = self.ddf_prev.replace(r.ddf_nm_s2);
        // (Capped, the link's jerk is not followed either.)
        let lead = if following { self.hold_lead(&refs, r, &d, ddf_prev) } else { 0.0 };
        let u_ff = refs.u_ref_nm + lead;
        let (u, saturated) = limit(u_ff - (self.gain * e)[0], self.u_max_nm);
        // Advance y over the sample: m2 y'' + b2 y' = c(t), c = F - d2^ with slope F' - d2^'.
        // While the torque is clipped the goal is not reachable: drive y with the
        // spring torque fed back (measured, or the ESO's estimate) instead, so the flat output does not
        // wind up away from the link (anti-windup of the reference generator).
        let (f_drive, df_drive) = if saturated {
            let k = self.model.k_nm_per_rad;
            let x = &input.x;
            (k * (x.q1_rad - x.q2_rad), k * (x.dq1_rad_s - x.dq2_rad_s))
        } else {
            (r.f_nm, r.df_nm_s)
        };
        let c0 = f_drive - d.d2_nm;
        let slope = df_drive - d.d2_dot_nm_s;
        self.flat = self.advance(&self.flat, c0, slope);
        let x_ref = [refs.x_ref[0], refs.x_ref[1], refs.x_ref[2], refs.x_ref[3]];
        Ok(ControlOutput { u_nm: u, y_rad: y, x_ref, saturated })
    }
}
