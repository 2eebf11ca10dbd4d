//! Extended-state observer (ESO) from the measured angles only.
//!
//! The seed's DOb takes the measured velocities as they are; from 16-bit
//! encoders they are differences of quantised angles, and the DOb passes
//! their noise to its estimate with gain `3 g m1`. The ESO estimates the
//! velocities and the disturbances together from the angles, so that noise
//! reaches the estimates only through the observer's own poles.
//!
//! Model (docs/design/control.md section 1, `x' = A x + B u - dis` with the disturbance
//! in the two acceleration channels, `a1 = d1/m1`, `a2 = d2/m2`, each a
//! polynomial of degree two):
//!
//! `z = [q1, q1', q2, q2', a1, a1', a1'', a2, a2', a2'']`,
//! `z' = F z + G u`, `y = C z = [q1, q2]`,
//!
//! observer `z^' = F z^ + G u + L (y - C z^)`. The gain cancels the spring's
//! coupling (it acts through the angles, which are measured), so the error
//! dynamics `F - L C` fall apart into one chain per joint,
//! `[e_q, e_v, e_a, e_a', e_a'']`, with characteristic polynomial
//! `s^5 + (l1 + b) s^4 + (l1 b + l2) s^3 - l3 s^2 - l4 s - l5`
//! (`b` = the joint's viscous term `b_i / m_i`), placed at
//! `(s + r g)^2 (s + g)^3 = s^5 + c1 s^4 + .. + c5` (`r` =
//! `observer.eso_velocity_ratio`): `l1 = c1 - b`, `l2 = c2 - l1 b`,
//! `l3 = -c3`, `l4 = -c4`, `l5 = -c5`.
//!
//! It is discretised exactly with the torque zero-order held and the angles
//! linear between samples (the `foh` of the DOb), in scaled coordinates
//! (`q, q'/g, a/g^2, a'/g^3, a''/g^4`: every entry of the observer matrix
//! is of order g). The split-phase form is that of the DOb with the angles
//! as the measured input: `est(k) = p(k) + M (x(k) - x(k-1)) + N (ū - u_a)`,
//! where `M` has non-zero columns only for the two angles, and the estimate
//! includes the state estimate `[q1^, q1'^, q2^, q2'^]`.

use nalgebra::{DMatrix, SMatrix, SVector, Vector2, Vector4};
use sea_core::config::ObserverConfig;
use sea_core::discretize::sample_polynomial;
use sea_core::{Estimate, NominalModel, State};

use crate::{Completion, ObserverError, Prediction};

type V10 = SVector<f64, 10>;
type M10 = SMatrix<f64, 10, 10>;
type M10x2 = SMatrix<f64, 10, 2>;

/// Rows of one joint's chain in `z`: angle, velocity, a, a', a''.
const CHAINS: [[usize; 5]; 2] = [[0, 1, 4, 5, 6], [2, 3, 7, 8, 9]];

/// The sampled observer in scaled coordinates.
#[derive(Debug, Clone, Default)]
struct Sampled {
    phi: M10,
    /// Response to the torque held over the sample.
    from_u: V10,
    /// Response to the angles at the start of the sample.
    from_y0: M10x2,
    /// Response to the angles' change over the sample (linear in time).
    ramp_y: M10x2,
    /// From the scaled state to the 16 rows `[dis, dis', dis'', x^]` of an estimate.
    out: SMatrix<f64, 16, 10>,
}

/// The position-only extended-state observer (module docs).
#[derive(Debug, Clone)]
pub struct ExtendedStateObserver {
    model: NominalModel,
    period_s: f64,
    max_bandwidth_rad_s: f64,
    /// The angle/velocity poles over the disturbance poles.
    velocity_ratio: f64,
    g: f64,
    m: Sampled,
    /// Scaled state estimate `D z^`.
    zeta: V10,
    /// The measured state of the last sample (what predictions are relative
    /// to; its angles are the observer's input).
    x_prev: Vector4<f64>,
    estimate: Estimate,
    /// The prediction of the next cycle and the torque it assumed.
    pending: Option<(V10, f64)>,
}

/// The angles `[q1, q2]` of a state vector, rad.
fn angles(x: &Vector4<f64>) -> Vector2<f64> {
    Vector2::new(x[0], x[2])
}

/// From the scaled state (scaling `d`) to the 16 rows `[dis, dis', dis'', x^]` of an estimate.
fn output_map(d: &V10) -> SMatrix<f64, 16, 10> {
    let mut s = SMatrix::<f64, 16, 10>::zeros();
    let rows = [(1, 4), (5, 5), (9, 6), (3, 7), (7, 8), (11, 9), (12, 0), (13, 1), (14, 2), (15, 3)];
    for (r, z) in rows {
        s[(r, z)] = 1.0 / d[z];
    }
    s
}

/// The scaling `D` of `z` at bandwidth g (module docs).
fn scaling(g: f64) -> V10 {
    let s = [1.0, 1.0 / g, 1.0 / (g * g), 1.0 / (g * g * g), 1.0 / (g * g * g * g)];
    let mut d = V10::zeros();
    for chain in CHAINS {
        for (i, &row) in chain.iter().enumerate() {
            d[row] = s[i];
        }
    }
    d
}

impl ExtendedStateObserver {
    /// An observer for `model` sampled at `period_s`, seeded at rest.
    pub fn new(model: &NominalModel, period_s: f64, config: &ObserverConfig) -> Result<Self, ObserverError> {
        let mut eso = Self {
            model: *model,
            period_s,
            max_bandwidth_rad_s: config.max_bandwidth_rad_s(period_s),
            velocity_ratio: config.eso_velocity_ratio,
            g: 0.0,
            m: Sampled::default(),
            zeta: V10::zeros(),
            x_prev: Vector4::zeros(),
            estimate: Estimate::default(),
            pending: None,
        };
        eso.set_bandwidth(config.bandwidth_rad_s)?;
        eso.reset(&State::default());
        Ok(eso)
    }

    /// The continuous `F`, `G` and gain `L` at bandwidth g (unscaled).
    fn continuous(&self, g: f64) -> (M10, V10, M10x2) {
        let a = self.model.a();
        let b = self.model.b();
        let mut f = M10::zeros();
        f.fixed_view_mut::<4, 4>(0, 0).copy_from(&a);
        let mut gu = V10::zeros();
        gu.fixed_rows_mut::<4>(0).copy_from(&b);
        let mut l = M10x2::zeros();
        for (j, chain) in CHAINS.iter().enumerate() {
            let [q, v, d0, d1, d2] = *chain;
            f[(v, d0)] = -1.0;
            f[(d0, d1)] = 1.0;
            f[(d1, d2)] = 1.0;
            let beta = -a[(v, v)];
            let r = self.velocity_ratio;
            let c = poly(&[r * g, r * g, g, g, g]);
            let l1 = c[0] - beta;
            let gains = [l1, c[1] - l1 * beta, -c[2], -c[3], -c[4]];
            for (row, gain) in [q, v, d0, d1, d2].into_iter().zip(gains) {
                l[(row, j)] = gain;
            }
        }
        // Cancel the angle terms of the velocity rows (the spring): output injection.
        for v in [1, 3] {
            l[(v, 0)] += a[(v, 0)];
            l[(v, 1)] += a[(v, 2)];
        }
        (f, gu, l)
    }

    fn discretise(&self, g: f64) -> Sampled {
        let (f, gu, l) = self.continuous(g);
        let mut c = SMatrix::<f64, 2, 10>::zeros();
        c[(0, 0)] = 1.0;
        c[(1, 2)] = 1.0;
        let d = scaling(g);
        let fo = f - l * c;
        let fs = DMatrix::from_fn(10, 10, |i, j| fo[(i, j)] * d[i] / d[j]);
        let inputs = DMatrix::from_fn(10, 3, |i, j| d[i] * if j == 0 { gu[i] } else { l[(i, j - 1)] });
        let (phi, gam) = sample_polynomial(&fs, &inputs, self.period_s, 1);
        Sampled {
            phi: M10::from_fn(|i, j| phi[(i, j)]),
            from_u: V10::from_fn(|i, _| gam[0][(i, 0)]),
            from_y0: M10x2::from_fn(|i, j| gam[0][(i, j + 1)]),
            ramp_y: M10x2::from_fn(|i, j| gam[1][(i, j + 1)]),
            out: output_map(&d),
        }
    }

    /// Current bandwidth g, rad/s.
    pub fn bandwidth_rad_s(&self) -> f64 {
        self.g
    }

    /// The latest estimate (with the state estimate).
    pub fn estimate(&self) -> &Estimate {
        &self.estimate
    }

    /// Re-seed at the measured state (angles and velocities as measured)
    /// with zero disturbance estimates.
    pub fn reset(&mut self, x: &State) {
        let mut z = V10::zeros();
        z.fixed_rows_mut::<4>(0).copy_from(&x.vector());
        self.zeta = z.component_mul(&scaling(self.g));
        self.x_prev = x.vector();
        self.pending = None;
        self.estimate = self.output_of(&self.zeta);
    }

    /// Change the bandwidth bumplessly: the estimates are kept.
    pub fn set_bandwidth(&mut self, g: f64) -> Result<(), ObserverError> {
        if !sea_core::limits::dob_bandwidth_ok(g, self.max_bandwidth_rad_s) {
            return Err(ObserverError::Bandwidth { value: g, max: self.max_bandwidth_rad_s });
        }
        let z = if self.g > 0.0 { self.zeta.component_div(&scaling(self.g)) } else { V10::zeros() };
        self.g = g;
        self.m = self.discretise(g);
        self.zeta = z.component_mul(&scaling(g));
        self.pending = None;
        Ok(())
    }

    /// The scaled state after one sample from the last one, for angles `y1`
    /// now and the torque `u` over the period.
    fn step(&self, y1: &Vector2<f64>, u: f64) -> V10 {
        let m = &self.m;
        let y0 = angles(&self.x_prev);
        m.phi * self.zeta + m.from_u * u + m.from_y0 * y0 + m.ramp_y * (y1 - y0)
    }

    /// Advance one sample: `x` measured now (only its angles are used), the
    /// torque applied over the last period. Returns the estimate at k.
    pub fn update(&mut self, x: &State, u_prev_nm: f64) -> Result<&Estimate, ObserverError> {
        if !(x.is_finite() && u_prev_nm.is_finite()) {
            return Err(ObserverError::NonFinite);
        }
        self.pending = None;
        self.zeta = self.step(&angles(&x.vector()), u_prev_nm);
        self.x_prev = x.vector();
        self.estimate = self.output_of(&self.zeta);
        Ok(&self.estimate)
    }

    /// Phase one of the split form: the estimate of the next cycle if its
    /// angles were those of the last one and the torque `u_assumed_nm`.
    pub fn predict(&mut self, u_assumed_nm: f64) -> Result<Prediction, ObserverError> {
        if !u_assumed_nm.is_finite() {
            return Err(ObserverError::NonFinite);
        }
        let zeta = self.step(&angles(&self.x_prev), u_assumed_nm);
        self.pending = Some((zeta, u_assumed_nm));
        Ok(Prediction { estimate: self.output_of(&zeta), x_ref: State::from_vector(&self.x_prev), u_assumed_nm })
    }

    /// Phase two: bring the observer to the cycle of `x` with the torque
    /// applied over the last period (equal to [`Self::update`] to rounding).
    pub fn complete(&mut self, x: &State, u_applied_nm: f64) -> Result<&Estimate, ObserverError> {
        let Some((zeta, u_assumed)) = self.pending.take() else {
            return self.update(x, u_applied_nm);
        };
        if !(x.is_finite() && u_applied_nm.is_finite()) {
            return Err(ObserverError::NonFinite);
        }
        let dy = angles(&x.vector()) - angles(&self.x_prev);
        self.zeta = zeta + self.m.ramp_y * dy + self.m.from_u * (u_applied_nm - u_assumed);
        self.x_prev = x.vector();
        self.estimate = self.output_of(&self.zeta);
        Ok(&self.estimate)
    }

    /// The split form's `M` and `N` at the current bandwidth.
    pub fn completion(&self) -> Completion {
        let s = &self.m.out;
        let my = s * self.m.ramp_y;
        let mut m = SMatrix::<f64, 16, 4>::zeros();
        m.set_column(0, &my.column(0));
        m.set_column(2, &my.column(1));
        Completion { bandwidth_rad_s: self.g, m, n: s * self.m.from_u, state: true }
    }

    fn output_of(&self, zeta: &V10) -> Estimate {
        crate::split::unstack16(&(self.m.out * zeta), true)
    }

    /// Spectral radius of the undriven update: `exp(-g T)` when the
    /// design holds.
    pub fn error_dynamics_radius(&self) -> f64 {
        self.m.phi.complex_eigenvalues().iter().fold(0.0, |r, c| r.max(c.norm()))
    }
}

/// Coefficients `c1..c5` of `prod (s + p_i)` (monic, leading one dropped).
fn poly(p: &[f64; 5]) -> [f64; 5] {
    let mut c = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for (n, &pi) in p.iter().enumerate() {
        for j in (1..=n + 1).rev() {
            c[j] += pi * c[j - 1];
        }
    }
    [c[1], c[2], c[3], c[4], c[5]]
}

#[cfg(test)]
#[path = "eso_tests.rs"]
mod tests;
