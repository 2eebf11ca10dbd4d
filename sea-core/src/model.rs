//! The nominal two-mass spring model of docs/design/control.md section 1 and the value
//! types that flow between plant, observer and controller.

use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};

/// Physical parameters of a two-mass SEA (motor, spring, link).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalModel {
    /// Motor-side inertia m1, kg m^2.
    pub m1_kgm2: f64,
    /// Link-side inertia m2, kg m^2.
    pub m2_kgm2: f64,
    /// Torsional spring stiffness k, N m/rad.
    pub k_nm_per_rad: f64,
    /// Motor viscous friction b1, N m s/rad.
    pub b1_nms_per_rad: f64,
    /// Link viscous friction b2, N m s/rad.
    pub b2_nms_per_rad: f64,
}

impl Default for NominalModel {
    /// The laboratory actuator of docs/design/control.md section 1.
    fn default() -> Self {
        Self { m1_kgm2: 2.2e-6, m2_kgm2: 4.0e-6, k_nm_per_rad: 0.14, b1_nms_per_rad: 1.18e-4, b2_nms_per_rad: 9.85e-5 }
    }
}

impl NominalModel {
    /// System matrix A of `x' = A x + B u - dis`.
    pub fn a(&self) -> Matrix4<f64> {
        let (m1, m2, k) = (self.m1_kgm2, self.m2_kgm2, self.k_nm_per_rad);
        let (b1, b2) = (self.b1_nms_per_rad, self.b2_nms_per_rad);
        Matrix4::new(
            0.0,
            1.0,
            0.0,
            0.0, //
            -k / m1,
            -b1 / m1,
            k / m1,
            0.0, //
            0.0,
            0.0,
            0.0,
            1.0, //
            k / m2,
            0.0,
            -k / m2,
            -b2 / m2,
        )
    }

    /// Input vector B of `x' = A x + B u - dis`.
    pub fn b(&self) -> Vector4<f64> {
        Vector4::new(0.0, 1.0 / self.m1_kgm2, 0.0, 0.0)
    }

    /// Spring torque `k (q1 - q2)` of a state, N m.
    pub fn spring_torque_nm(&self, x: &State) -> f64 {
        self.k_nm_per_rad * (x.q1_rad - x.q2_rad)
    }
}

/// Measured (or true) actuator state `x = [q1, q1', q2, q2']`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct State {
    /// Motor angle, rad.
    pub q1_rad: f64,
    /// Motor velocity, rad/s.
    pub dq1_rad_s: f64,
    /// Link angle, rad.
    pub q2_rad: f64,
    /// Link velocity, rad/s.
    pub dq2_rad_s: f64,
}

impl State {
    /// As the column vector `[q1, q1', q2, q2']`.
    pub fn vector(&self) -> Vector4<f64> {
        Vector4::new(self.q1_rad, self.dq1_rad_s, self.q2_rad, self.dq2_rad_s)
    }

    /// From the column vector `[q1, q1', q2, q2']`.
    pub fn from_vector(v: &Vector4<f64>) -> Self {
        Self { q1_rad: v[0], dq1_rad_s: v[1], q2_rad: v[2], dq2_rad_s: v[3] }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        all_finite(&[self.q1_rad, self.dq1_rad_s, self.q2_rad, self.dq2_rad_s])
    }
}

/// True when no value is NaN or infinite: no exponent field is all ones.
/// Adding one to the exponent field carries into the sign bit exactly for
/// those, so the OR of the sums has its top bit set when one is not finite
/// (integer operations without a branch that vectorise: a check in every cycle).
#[inline]
pub fn all_finite(values: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7ff << 52;
    values.iter().fold(0u64, |any, v| any | ((v.to_bits() & EXPONENT) + (1 << 52))) >> 63 == 0
}

/// Output of the disturbance observer: `dis^` and its first two derivatives
/// for all four state channels (units of `x'`, i.e. rad/s and rad/s^2 per channel).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Estimate {
    /// `dis^`; channels 1 and 3 are `d1/m1` and `d2/m2` (rad/s^2), 0 and 2 should stay near 0.
    pub dis: Vector4<f64>,
    /// `dis^'` (one more 1/s).
    pub dis_dot: Vector4<f64>,
    /// `dis^''` (two more 1/s).
    pub dis_ddot: Vector4<f64>,
    /// The observer's estimate of the state `[q1, q1', q2, q2']` (rad, rad/s),
    /// if it makes one (the ESO; the DOb takes the measured state as it is).
    pub state: Option<Vector4<f64>>,
}

/// Disturbance torques the controller uses, derived from an [`Estimate`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DisturbanceTorques {
    /// Collocated disturbance `d1^ = m1 dis^[1]`, N m.
    pub d1_nm: f64,
    /// Non-collocated disturbance `d2^ = m2 dis^[3]`, N m.
    pub d2_nm: f64,
    /// `d2^'`, N m/s.
    pub d2_dot_nm_s: f64,
    /// `d2^''`, N m/s^2.
    pub d2_ddot_nm_s2: f64,
}

impl Estimate {
    /// Torques `d1^, d2^, d2^', d2^''` with the nominal inertias.
    pub fn torques(&self, model: &NominalModel) -> DisturbanceTorques {
        DisturbanceTorques {
            d1_nm: model.m1_kgm2 * self.dis[1],
            d2_nm: model.m2_kgm2 * self.dis[3],
            d2_dot_nm_s: model.m2_kgm2 * self.dis_dot[3],
            d2_ddot_nm_s2: model.m2_kgm2 * self.dis_ddot[3],
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        let state = self.state.unwrap_or_default();
        all_finite(self.dis.as_slice())
            & all_finite(self.dis_dot.as_slice())
            & all_finite(self.dis_ddot.as_slice())
            & all_finite(state.as_slice())
    }
}

/// A force reference sample with its analytic derivatives.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ForceRef {
    /// Desired spring torque `F_des`, N m.
    pub f_nm: f64,
    /// `F_des'`, N m/s.
    pub df_nm_s: f64,
    /// `F_des''`, N m/s^2.
    pub ddf_nm_s2: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_motion_matches_the_equations() {
        let m = NominalModel::default();
        let x = Vector4::new(0.3, -1.0, 0.1, 2.0);
        let u = 0.01;
        let xd = m.a() * x + m.b() * u;
        let f = m.k_nm_per_rad * (x[0] - x[2]);
        let q1dd = (u - m.b1_nms_per_rad * x[1] - f) / m.m1_kgm2;
        let q2dd = (f - m.b2_nms_per_rad * x[3]) / m.m2_kgm2;
        assert_eq!(xd[0], x[1]);
        assert!((xd[1] - q1dd).abs() < 1e-9 * q1dd.abs());
        assert_eq!(xd[2], x[3]);
        assert!((xd[3] - q2dd).abs() < 1e-9 * q2dd.abs());
    }

    proptest::proptest! {
        #[test]
        fn all_finite_is_every_is_finite(bits in proptest::collection::vec(proptest::num::u64::ANY, 0..24), at in 0usize..24, odd in 0usize..6) {
            let mut values: Vec<f64> = bits.into_iter().map(f64::from_bits).collect();
            // Plant the edge cases too: the infinities, NaNs, the largest finite and subnormal values.
            let special = [f64::INFINITY, f64::NEG_INFINITY, f64::NAN, f64::MAX, -f64::MIN_POSITIVE / 2.0, -0.0];
            if !values.is_empty() {
                let i = at % values.len();
                values[i] = special[odd];
            }
            proptest::prop_assert_eq!(all_finite(&values), values.iter().all(|v| v.is_finite()));
        }
    }
}
