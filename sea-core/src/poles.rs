//! Pole placement for the 4-state SEA model (Ackermann's formula).
//!
//! `K` is the row vector of `u = u_ref - K (x - x_ref)` in state order
//! `[q1, q1', q2, q2']`, so the closed loop is `e' = (A - B K) e`.

use nalgebra::{Matrix4, RowVector4, Vector4};

use crate::discretize::sample;
use crate::{ModelError, NominalModel};

/// Continuous-time design: `K` such that `A - B K` has the given poles (rad/s).
pub fn continuous_gains(model: &NominalModel, poles: &[f64; 4]) -> Result<RowVector4<f64>, ModelError> {
    check_stable(poles)?;
    ackermann(&model.a(), &model.b(), poles)
}

/// Discrete-time design on the zero-order-hold model `(Φ, Γ)` at period
/// `period_s`: `K` such that `Φ - Γ K` has the poles `z = exp(p T)`.
pub fn discrete_gains(model: &NominalModel, poles: &[f64; 4], period_s: f64) -> Result<RowVector4<f64>, ModelError> {
    check_stable(poles)?;
    let (phi, gamma) = zoh_model(model, period_s);
    ackermann(&phi, &gamma, &poles.map(|p| (p * period_s).exp()))
}

/// Zero-order-hold model `x(k+1) = Φ x(k) + Γ u(k)` of the nominal plant.
pub fn zoh_model(model: &NominalModel, period_s: f64) -> (Matrix4<f64>, Vector4<f64>) {
    let a = nalgebra::DMatrix::from_column_slice(4, 4, model.a().as_slice());
    let b = nalgebra::DMatrix::from_column_slice(4, 1, model.b().as_slice());
    let s = sample(&a, &b, period_s);
    (Matrix4::from_column_slice(s.phi.as_slice()), Vector4::from_column_slice(s.gamma_hold.as_slice()))
}

/// Coefficients `[c0, c1, c2, c3]` of the monic polynomial
/// `s^4 + c3 s^3 + c2 s^2 + c1 s + c0` whose roots are `roots`.
pub fn monic_coefficients(roots: &[f64; 4]) -> [f64; 4] {
    // Multiply out (s - r0)(s - r1)(s - r2)(s - r3); poly[i] is the coefficient of s^i.
    let mut poly = [1.0, 0.0, 0.0, 0.0, 0.0];
    for (deg, &r) in roots.iter().enumerate() {
        for i in (0..=deg + 1).rev() {
            let shifted = if i > 0 { poly[i - 1] } else { 0.0 };
            poly[i] = shifted - r * if i <= deg { poly[i] } else { 0.0 };
        }
    }
    [poly[0], poly[1], poly[2], poly[3]]
}

/// Ackermann's formula: the `K` that gives `A - B K` the characteristic
/// polynomial with the given roots. Works for continuous (s-plane) and
/// discrete (z-plane, with `Φ`, `Γ`) pairs alike; the roots are not checked.
pub fn ackermann(a: &Matrix4<f64>, b: &Vector4<f64>, roots: &[f64; 4]) -> Result<RowVector4<f64>, ModelError> {
    // Scale time so that the matrix powers stay well conditioned:
    // (A/w) - (B/w) K has the roots r/w, and K is unchanged.
    let w = roots.iter().fold(1.0_f64, |acc, r| acc.max(r.abs()));
    let (a, b) = (a / w, b / w);
    let scaled: [f64; 4] = roots.map(|r| r / w);
    let ctrb = Matrix4::from_columns(&[b, a * b, a * a * b, a * a * a * b]);
    // w^T = e4^T C^{-1}  <=>  C^T w = e4
    let lu = ctrb.transpose().lu();
    let e4 = Vector4::new(0.0, 0.0, 0.0, 1.0);
    let w_row = lu.solve(&e4).ok_or(ModelError::NotControllable)?;
    if !w_row.iter().all(|v| v.is_finite()) {
        return Err(ModelError::NotControllable);
    }
    let c = monic_coefficients(&scaled);
    let a2 = a * a;
    let a3 = a2 * a;
    let phi = a3 * a + a3 * c[3] + a2 * c[2] + a * c[1] + Matrix4::identity() * c[0];
    Ok(w_row.transpose() * phi)
}

/// Check that continuous-time poles are finite and strictly stable.
pub fn check_stable(poles: &[f64; 4]) -> Result<(), ModelError> {
    match poles.iter().find(|p| !(p.is_finite() && **p < 0.0)) {
        Some(p) => Err(ModelError::UnstablePole(*p)),
        None => Ok(()),
    }
}

/// A pole set typed by the operator (the dashboard, `sea param --poles`) that is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolesInputError {
    /// Something between the commas is not a number.
    #[error("`{0}` is not four numbers separated by commas")]
    NotNumbers(String),
    /// Numbers, but not four.
    #[error("`{0}`: four poles are needed, e.g. -75,-75,-100,-100")]
    NotFour(String),
    /// A pole outside the range of [`crate::limits::pole_ok`].
    #[error("pole {value} rad/s is out of range: must be < 0 and >= -{max} rad/s")]
    OutOfRange {
        /// The pole, rad/s.
        value: f64,
        /// The fastest allowed `|p|`, rad/s.
        max: f64,
    },
}

/// Four comma-separated poles, rad/s (`-75,-75,-100,-100`; spaces allowed).
/// The range is not checked: see [`check_poles_range`].
pub fn parse_poles(text: &str) -> Result<[f64; 4], PolesInputError> {
    let values: Result<Vec<f64>, _> = text.split(',').map(|v| v.trim().parse::<f64>()).collect();
    let values = values.map_err(|_| PolesInputError::NotNumbers(text.to_string()))?;
    values.try_into().map_err(|_| PolesInputError::NotFour(text.to_string()))
}

/// The first pole outside the range allowed at sample period `period_s`
/// ([`crate::limits::pole_ok`]), as an error.
pub fn check_poles_range(poles: &[f64; 4], period_s: f64) -> Result<(), PolesInputError> {
    match poles.iter().find(|p| !crate::limits::pole_ok(**p, period_s)) {
        Some(&value) => Err(PolesInputError::OutOfRange { value, max: crate::limits::rate_max_rad_s(period_s) }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_of_known_polynomial() {
        // (s+1)(s+2)(s+3)(s+4) = s^4 + 10 s^3 + 35 s^2 + 50 s + 24
        assert_eq!(monic_coefficients(&[-1.0, -2.0, -3.0, -4.0]), [24.0, 50.0, 35.0, 10.0]);
    }

    /// Assert that the eigenvalues of `m` are `want` (with multiplicity).
    ///
    /// A repeated pole is a defective eigenvalue: any eigen-solver returns it
    /// split by O(sqrt(eps)) (here ~3e-5 relative) even for an exact matrix,
    /// while the centroid of the split cluster is accurate to O(eps). So each
    /// cluster's centroid must match to 1e-6 relative, and each member to 1e-4.
    fn assert_eigenvalues(m: &Matrix4<f64>, want: &[f64; 4]) {
        let ev: Vec<_> = m.complex_eigenvalues().iter().copied().collect();
        let mut used = [false; 4];
        let mut distinct: Vec<f64> = want.to_vec();
        distinct.dedup();
        for &p in &distinct {
            let mult = want.iter().filter(|&&w| w == p).count();
            let mut members = Vec::new();
            for _ in 0..mult {
                let (i, _) = ev
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| !used[*i])
                    .map(|(i, c)| (i, (c - nalgebra::Complex::new(p, 0.0)).norm()))
                    .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
                    .unwrap();
                used[i] = true;
                members.push(ev[i]);
            }
            let centroid = members.iter().sum::<nalgebra::Complex<f64>>() / mult as f64;
            assert!((centroid.re - p).abs() <= 1e-6 * p.abs(), "centroid {centroid} vs {p}");
            assert!(centroid.im.abs() <= 1e-6 * p.abs(), "centroid {centroid} vs {p}");
            for c in members {
                assert!((c - nalgebra::Complex::new(p, 0.0)).norm() <= 1e-4 * p.abs(), "eigenvalue {c} vs {p}");
            }
        }
    }

    #[test]
    fn continuous_closed_loop_has_the_requested_poles() {
        let model = NominalModel::default();
        for poles in [[-75.0, -75.0, -100.0, -100.0], [-120.0, -120.0, -125.0, -125.0], [-50.0, -80.0, -300.0, -900.0]]
        {
            let k = continuous_gains(&model, &poles).unwrap();
            let acl = model.a() - model.b() * k;
            // Characteristic polynomial coefficients are the well-conditioned check.
            let want = monic_coefficients(&poles);
            let got = charpoly(&acl);
            for i in 0..4 {
                assert!((got[i] - want[i]).abs() <= 1e-6 * want[i].abs(), "coeff {i}: {} vs {}", got[i], want[i]);
            }
            assert_eigenvalues(&acl, &poles);
        }
    }

    #[test]
    fn discrete_closed_loop_has_poles_exp_pt() {
        let model = NominalModel::default();
        let t = 5e-4;
        for poles in [[-75.0, -75.0, -100.0, -100.0], [-120.0, -120.0, -125.0, -125.0]] {
            let k = discrete_gains(&model, &poles, t).unwrap();
            let (phi, gamma) = zoh_model(&model, t);
            let want = poles.map(|p| (p * t).exp());
            assert_eigenvalues(&(phi - gamma * k), &want);
            // Sampling the continuous closed loop exactly gives z = exp(pT) too.
            let kc = continuous_gains(&model, &poles).unwrap();
            let acl = (model.a() - model.b() * kc) * t;
            assert_eigenvalues(&acl.exp(), &want);
        }
    }

    /// Characteristic polynomial of a 4x4 matrix by Faddeev-LeVerrier (independent of Ackermann).
    fn charpoly(a: &Matrix4<f64>) -> [f64; 4] {
        let mut c = [0.0; 5];
        c[4] = 1.0;
        let mut m = Matrix4::<f64>::zeros();
        for k in 1..=4 {
            m = a * m + Matrix4::identity() * c[5 - k];
            c[4 - k] = -(a * m).trace() / k as f64;
        }
        [c[0], c[1], c[2], c[3]]
    }

    #[test]
    fn typed_poles_are_four_numbers_in_range() {
        assert_eq!(parse_poles("-80, -80, -120,-120"), Ok([-80.0, -80.0, -120.0, -120.0]));
        assert_eq!(
            parse_poles("a,b,c,d").unwrap_err().to_string(),
            "`a,b,c,d` is not four numbers separated by commas"
        );
        assert_eq!(parse_poles("").unwrap_err(), PolesInputError::NotNumbers(String::new()));
        assert_eq!(
            parse_poles("-80,-80,-120").unwrap_err().to_string(),
            "`-80,-80,-120`: four poles are needed, e.g. -75,-75,-100,-100"
        );
        assert_eq!(check_poles_range(&[-80.0, -80.0, -120.0, -2000.0], 0.0005), Ok(()));
        for bad in [5.0, 0.0, -2001.0, f64::NAN] {
            let e = check_poles_range(&[-80.0, bad, -120.0, -120.0], 0.0005).unwrap_err();
            assert!(matches!(e, PolesInputError::OutOfRange { max: 2000.0, .. }), "{bad}: {e}");
        }
        assert_eq!(
            check_poles_range(&[-3000.0; 4], 0.0005).unwrap_err().to_string(),
            "pole -3000 rad/s is out of range: must be < 0 and >= -2000 rad/s"
        );
    }

    #[test]
    fn unstable_poles_are_refused() {
        assert!(check_stable(&[-1.0, -2.0, 0.0, -3.0]).is_err());
        assert!(check_stable(&[-1.0, f64::NAN, -1.0, -3.0]).is_err());
        assert!(check_stable(&[-1.0, -1.0, -1.0, -3.0]).is_ok());
    }
}
