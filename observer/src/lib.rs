//! Second-order state-space disturbance observer (CONTROL.md section 2).
//!
//! It estimates `dis`, `dis'` and `dis''` in all four channels of
//! `x' = A x + B u - dis` from the measured state and the applied torque only.
//! The observer is linear and is discretised exactly (matrix exponential of the
//! augmented system): the torque is zero-order held, as the drive holds it, and
//! the state is held or interpolated linearly between samples (`state_hold`).
//!
//! Internally the auxiliary vectors are scaled, `w1 = z1`, `w2 = z2/g`,
//! `w3 = z3/g^2`, so that the observer matrix has entries of order `g` and its
//! exponential stays accurate for any bandwidth. Because all `L_i` are scalar
//! multiples of the identity, the 12-state observer is four identical 3-state
//! filters, one per channel, driven by a coupled input.
//!
//! A step is allocation-free; only a bandwidth change recomputes the
//! discretisation.

use nalgebra::{DMatrix, Matrix3, Matrix3x4, Matrix4, RowVector4, Vector4};
use sea_core::config::{ObserverConfig, StateHold};
use sea_core::discretize::sample_polynomial;
use sea_core::{Estimate, NominalModel, State};
use thiserror::Error;

/// Why the observer refused an input or a setting.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ObserverError {
    /// Bandwidth not finite, `<= 0`, or above the configured maximum.
    #[error("DOb bandwidth {value} rad/s is out of range: must be > 0 and <= {max} rad/s")]
    Bandwidth {
        /// Requested bandwidth, rad/s.
        value: f64,
        /// Largest allowed bandwidth, rad/s.
        max: f64,
    },
    /// A state or torque sample is not finite; the observer state is unchanged.
    #[error("non-finite observer input (state or torque)")]
    NonFinite,
}

/// The second-order DOb of CONTROL.md section 2.
#[derive(Debug, Clone)]
pub struct DisturbanceObserver {
    a: Matrix4<f64>,
    b: Vector4<f64>,
    period_s: f64,
    hold: StateHold,
    max_bandwidth_rad_s: f64,
    g: f64,
    phi: Matrix3<f64>,
    /// `P_j = ∫_0^T exp(F3 (T - s)) (s/T)^j ds`, j = 0 (hold), 1 (ramp), 2 (quadratic).
    p: [Matrix3<f64>; 3],
    /// Scaled auxiliary state: rows w1, w2, w3; one column per channel.
    w: Matrix3x4<f64>,
    x_prev: Vector4<f64>,
    x_prev2: Vector4<f64>,
    estimate: Estimate,
}

impl DisturbanceObserver {
    /// An observer for `model` sampled at `period_s`, seeded at rest (`x = 0`).
    pub fn new(model: &NominalModel, period_s: f64, config: &ObserverConfig) -> Result<Self, ObserverError> {
        let mut dob = Self {
            a: model.a(),
            b: model.b(),
            period_s,
            hold: config.state_hold,
            max_bandwidth_rad_s: config.max_bandwidth_rad_s(period_s),
            g: 0.0,
            phi: Matrix3::zeros(),
            p: [Matrix3::zeros(); 3],
            x_prev2: Vector4::zeros(),
            w: Matrix3x4::zeros(),
            x_prev: Vector4::zeros(),
            estimate: Estimate::default(),
        };
        dob.set_bandwidth(config.bandwidth_rad_s)?;
        dob.reset(&State::default());
        Ok(dob)
    }

    /// Current bandwidth g, rad/s.
    pub fn bandwidth_rad_s(&self) -> f64 {
        self.g
    }

    /// The latest estimate.
    pub fn estimate(&self) -> &Estimate {
        &self.estimate
    }

    /// Re-seed at the measured state with zero disturbance estimates
    /// (used at start and restart so nothing kicks).
    pub fn reset(&mut self, x: &State) {
        self.x_prev = x.vector();
        self.x_prev2 = self.x_prev;
        self.estimate = Estimate::default();
        self.seed_from_estimate();
    }

    /// Change the bandwidth bumplessly: the estimates `dis^, dis^', dis^''` are
    /// kept and the auxiliary state re-seeded with the new gains.
    pub fn set_bandwidth(&mut self, g: f64) -> Result<(), ObserverError> {
        if !(g.is_finite() && g > 0.0 && g <= self.max_bandwidth_rad_s) {
            return Err(ObserverError::Bandwidth { value: g, max: self.max_bandwidth_rad_s });
        }
        let f3 = DMatrix::from_row_slice(3, 3, &[-3.0 * g, g, 0.0, -3.0 * g, 0.0, g, -g, 0.0, 0.0]);
        let (phi, p) = sample_polynomial(&f3, &DMatrix::identity(3, 3), self.period_s, 2);
        self.phi = Matrix3::from_column_slice(phi.as_slice());
        for (dst, src) in self.p.iter_mut().zip(&p) {
            *dst = Matrix3::from_column_slice(src.as_slice());
        }
        self.g = g;
        self.seed_from_estimate();
        Ok(())
    }

    /// Advance one sample: `x` is the state measured now (sample k), `u_prev_nm`
    /// the torque applied over the last period (k-1 to k). Returns the estimate at k.
    pub fn update(&mut self, x: &State, u_prev_nm: f64) -> Result<&Estimate, ObserverError> {
        let x1 = x.vector();
        if !(x.is_finite() && u_prev_nm.is_finite()) {
            return Err(ObserverError::NonFinite);
        }
        let (xm, x0) = (self.x_prev2, self.x_prev);
        let mut w = self.phi * self.w + self.p[0] * self.input_terms(&x0, u_prev_nm, true);
        match self.hold {
            StateHold::Zoh => {}
            StateHold::Foh => w += self.p[1] * self.input_terms(&(x1 - x0), 0.0, false),
            StateHold::Quadratic => {
                // x(τ) = x0 + τ (x1 - x-1)/2 + τ^2 (x1 - 2 x0 + x-1)/2 through samples k-2, k-1, k.
                w += self.p[1] * self.input_terms(&((x1 - xm) * 0.5), 0.0, false);
                w += self.p[2] * self.input_terms(&((x1 - x0 * 2.0 + xm) * 0.5), 0.0, false);
            }
        }
        self.w = w;
        self.x_prev2 = x0;
        self.x_prev = x1;
        self.estimate = self.output(&x1);
        Ok(&self.estimate)
    }

    /// Rows of the scaled observer input for state `x` and torque `u`:
    /// with `r = A x + B u + L1 x`, `S1 = L1 r - L2 x`, `S2 = (L2 r - L3 x)/g`, `S3 = L3 r / g^2`.
    fn input_terms(&self, x: &Vector4<f64>, u: f64, with_input: bool) -> Matrix3x4<f64> {
        let g = self.g;
        let mut r = self.a * x + x * (3.0 * g);
        if with_input {
            r += self.b * u;
        }
        let r = r.transpose();
        let xt = x.transpose();
        Matrix3x4::from_rows(&[
            r * (3.0 * g) - xt * (3.0 * g * g),
            r * (3.0 * g) - xt * (g * g),
            RowVector4::from(r * g),
        ])
    }

    /// Estimates from the scaled state: `dis^ = z1 - L1 x` etc.
    fn output(&self, x: &Vector4<f64>) -> Estimate {
        let g = self.g;
        Estimate {
            dis: (self.w.row(0) - x.transpose() * (3.0 * g)).transpose(),
            dis_dot: (self.w.row(1) * g - x.transpose() * (3.0 * g * g)).transpose(),
            dis_ddot: (self.w.row(2) * (g * g) - x.transpose() * (g * g * g)).transpose(),
        }
    }

    /// `z_i = est_i + L_i x` at the last state, in scaled form.
    fn seed_from_estimate(&mut self) {
        let g = self.g;
        let x = self.x_prev.transpose();
        let e = &self.estimate;
        self.w = Matrix3x4::from_rows(&[
            e.dis.transpose() + x * (3.0 * g),
            (e.dis_dot.transpose() + x * (3.0 * g * g)) / g,
            (e.dis_ddot.transpose() + x * (g * g * g)) / (g * g),
        ]);
    }
}

#[cfg(test)]
mod tests;
