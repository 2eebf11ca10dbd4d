//! Exact discretisation of linear systems by the matrix exponential of an
//! augmented system (Van Loan), for inputs held constant or varying linearly
//! over one sample.

use nalgebra::DMatrix;

/// Exact sampled form of `z' = F z + G w` over one period `T` when the input
/// is `w(t) = w0 + (t/T) dw` on `[0, T]`:
/// `z(T) = phi z(0) + gamma_hold w0 + gamma_ramp dw`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampled {
    /// `exp(F T)`.
    pub phi: DMatrix<f64>,
    /// `∫_0^T exp(F (T - s)) ds G` (zero-order-hold input matrix).
    pub gamma_hold: DMatrix<f64>,
    /// `∫_0^T exp(F (T - s)) (s/T) ds G` (the ramp part of a first-order hold).
    pub gamma_ramp: DMatrix<f64>,
}

/// Discretise `z' = F z + G w` exactly over `period_s`.
///
/// The exponential is taken of `[[F T, I, 0], [0, 0, I], [0, 0, 0]]` (size 3n)
/// so that the (possibly large) input matrix does not enter the scaling and
/// squaring; `G T` is applied afterwards. `f` must be square and `g` must have
/// as many rows as `f`.
pub fn sample(f: &DMatrix<f64>, g: &DMatrix<f64>, period_s: f64) -> Sampled {
    let (phi, mut gammas) = sample_polynomial(f, g, period_s, 1);
    let gamma_ramp = gammas.pop().unwrap_or_else(|| DMatrix::zeros(f.nrows(), g.ncols()));
    let gamma_hold = gammas.pop().unwrap_or_else(|| DMatrix::zeros(f.nrows(), g.ncols()));
    Sampled { phi, gamma_hold, gamma_ramp }
}

/// Exact sampled form of `z' = F z + G w` for a polynomial input
/// `w(t) = Σ_j c_j (t/T)^j`, `j = 0..=degree`:
/// `z(T) = Φ z(0) + Σ_j Γ_j c_j` with `Γ_j = ∫_0^T exp(F (T - s)) (s/T)^j ds G`.
/// Returns `(Φ, [Γ_0, ..., Γ_degree])`.
///
/// The exponential is taken of the chain `[[F T, I, 0, ..], [0, 0, I, ..], .., [0, .., 0]]`
/// (size `(degree + 2) n`), whose first block row holds `∫_0^1 e^{F T (1-τ)} τ^j / j! dτ`;
/// the input matrix `G T` is applied afterwards so that it does not enter the
/// scaling and squaring.
pub fn sample_polynomial(
    f: &DMatrix<f64>,
    g: &DMatrix<f64>,
    period_s: f64,
    degree: usize,
) -> (DMatrix<f64>, Vec<DMatrix<f64>>) {
    let n = f.nrows();
    assert_eq!(f.ncols(), n, "F must be square");
    assert_eq!(g.nrows(), n, "G must have as many rows as F");
    let blocks = degree + 2;
    let mut m = DMatrix::<f64>::zeros(blocks * n, blocks * n);
    m.view_mut((0, 0), (n, n)).copy_from(&(f * period_s));
    for j in 1..blocks {
        m.view_mut(((j - 1) * n, j * n), (n, n)).fill_with_identity();
    }
    let e = m.exp();
    let gt = g * period_s;
    let mut factorial = 1.0;
    let gammas = (0..=degree)
        .map(|j| {
            if j > 0 {
                factorial *= j as f64;
            }
            e.view((0, (j + 1) * n), (n, n)) * &gt * factorial
        })
        .collect();
    (e.view((0, 0), (n, n)).into_owned(), gammas)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_system_matches_closed_form() {
        // z' = -a z + w, w = w0 + (t/T) dw
        let (a, t) = (3.0_f64, 0.2_f64);
        let s = sample(&DMatrix::from_element(1, 1, -a), &DMatrix::from_element(1, 1, 1.0), t);
        let phi = (-a * t).exp();
        let hold = (1.0 - phi) / a;
        // ∫_0^T e^{-a(T-s)} s/T ds = (1/T) [T/a - (1 - e^{-aT})/a^2]
        let ramp = (t / a - (1.0 - phi) / (a * a)) / t;
        assert!((s.phi[(0, 0)] - phi).abs() < 1e-14);
        assert!((s.gamma_hold[(0, 0)] - hold).abs() < 1e-14);
        assert!((s.gamma_ramp[(0, 0)] - ramp).abs() < 1e-14);
    }

    #[test]
    fn polynomial_input_on_a_double_integrator() {
        // y'' = w with w = c2 (t/T)^2 + c3 (t/T)^3: y(T) = T^2 (c2/12 + c3/20), y'(T) = T (c2/3 + c3/4)
        let f = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let g = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let t = 0.3;
        let (_, gam) = sample_polynomial(&f, &g, t, 3);
        assert!((gam[2][(0, 0)] - t * t / 12.0).abs() < 1e-14);
        assert!((gam[3][(0, 0)] - t * t / 20.0).abs() < 1e-14);
        assert!((gam[2][(1, 0)] - t / 3.0).abs() < 1e-14);
        assert!((gam[3][(1, 0)] - t / 4.0).abs() < 1e-14);
    }

    #[test]
    fn double_integrator_with_ramp_input() {
        // y'' = w: with w = w0 + (t/T) dw, y(T) = y0 + T v0 + w0 T^2/2 + dw T^2/6
        let f = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let g = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let t = 0.5;
        let s = sample(&f, &g, t);
        assert!((s.gamma_hold[(0, 0)] - t * t / 2.0).abs() < 1e-14);
        assert!((s.gamma_ramp[(0, 0)] - t * t / 6.0).abs() < 1e-14);
        assert!((s.gamma_hold[(1, 0)] - t).abs() < 1e-14);
        assert!((s.gamma_ramp[(1, 0)] - t / 2.0).abs() < 1e-14);
    }
}
