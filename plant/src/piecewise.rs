//! Whole periods of RK4 substeps in closed form where the dynamics are affine.
//!
//! Without motor friction, the plant's right-hand side is affine in the
//! state on each side of its switches (the spring's backlash edges, each
//! contact pad's touch and release), `x' = A x + b u + c`. On an affine
//! right-hand side one RK4 substep of length `h` is exactly
//! `x+ = R x + r u + o` with `R = I + hA + (hA)²/2 + (hA)³/6 + (hA)⁴/24`,
//! `r = P b`, `o = P c`, `P = h (I + hA/2 + (hA)²/6 + (hA)³/24)`, and `n`
//! substeps under one torque are `x_n = Rⁿ x + S (r u + o)`,
//! `S = I + R + … + Rⁿ⁻¹`: the same integrator (equal up to rounding), one
//! matrix-vector product per period instead of `4 n` chained evaluations of
//! the right-hand side.
//!
//! A period takes the closed form only while the whole path, with the RK4
//! stage points on it, stays on the sides of every switch that its start is
//! on: each deciding switch function keeps its sign at both ends with a
//! margin of twice its change plus the period times its rates at the two
//! ends (a path that reverses its way toward the switch inside the period
//! is caught by that rate term), and the piece's fastest mode turns less
//! than a radian in a period (else a path can swing across a switch and
//! back between two ends that look alike). Any other period, one whose
//! torque changes inside it, and every period with friction, is the plain
//! RK4 of [`crate::sim`].

use nalgebra::{Matrix4, Vector4};

/// The affine pieces of the plant's dynamics, described by what changes
/// between them (all in the state `[q1, q1', q2, q2']`, rad and rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct AffineShape {
    /// Spring stiffness, N m/rad.
    pub k_nm_per_rad: f64,
    /// Half the spring's dead band, rad (0: none).
    pub half_backlash_rad: f64,
    /// Motor viscous damping, N m s/rad.
    pub b1_nms_per_rad: f64,
    /// Link viscous damping, N m s/rad.
    pub b2_nms_per_rad: f64,
    /// 1 / motor inertia, 1/(kg m²).
    pub inv_m1: f64,
    /// 1 / link inertia, 1/(kg m²).
    pub inv_m2: f64,
    /// Contact pads: (touch angle rad, stiffness N m/rad, damping N m s/rad).
    pub pads: Option<[(f64, f64, f64); 2]>,
}

/// Which side of each switch: spring (0 slack below, 1 dead band, 2 taut
/// above) and whether each pad pushes.
#[derive(Debug, Clone, Copy)]
struct Side {
    spring: usize,
    pads: [bool; 2],
}

impl Side {
    fn index(self) -> usize {
        self.spring * 4 + usize::from(self.pads[0]) * 2 + usize::from(self.pads[1])
    }
}

/// A whole period of RK4 substeps of one affine piece in closed form.
#[derive(Debug, Clone)]
struct Piece {
    /// Rⁿ.
    map: [[f64; 4]; 4],
    /// S r (per N m) and S o.
    input: [f64; 4],
    offset: [f64; 4],
    /// The right-hand side's row of q2'' (x' = a x + b u + c; the torque does not enter it).
    a3: [f64; 4],
    c3: f64,
    /// Its fastest mode turns less than a radian in a period (|λ|max T <= 1),
    /// so the margin covers the path between the ends (see [`Pieces::period`]).
    slow_enough: bool,
}

/// The closed-form periods of every piece, for one period and substep count.
#[derive(Debug, Clone)]
pub(crate) struct Pieces {
    shape: AffineShape,
    period_s: f64,
    /// Indexed by [`Side::index`]; those that cannot occur are unused.
    pieces: Vec<Piece>,
}

impl Pieces {
    /// The pieces of `shape` for periods of `period_s` made of `substeps` RK4 substeps.
    pub fn new(shape: AffineShape, period_s: f64, substeps: u32) -> Self {
        let mut pieces = Vec::with_capacity(12);
        for spring in 0..3 {
            for pads in [[false, false], [false, true], [true, false], [true, true]] {
                pieces.push(piece(&shape, Side { spring, pads }, period_s, substeps));
            }
        }
        Self { shape, period_s, pieces }
    }

    /// A whole period from `x` under a constant torque `u_nm` in closed
    /// form, or `None` if its path may leave `x`'s piece.
    pub fn period(&self, x: &[f64; 4], u_nm: f64) -> Option<[f64; 4]> {
        let s = &self.shape;
        let half = s.half_backlash_rad;
        let d = x[0] - x[2];
        let spring = if half == 0.0 || d > half {
            2
        } else if d < -half {
            0
        } else {
            1
        };
        // A pad pushes while it is touched (q2 - at > 0) and its force
        // k (q2 - at) + c q2' is positive.
        let (mut touch, mut push, mut pads) = ([0.0; 2], [0.0; 2], [false; 2]);
        if let Some(p) = &s.pads {
            for i in 0..2 {
                let (at, k, c) = p[i];
                touch[i] = x[2] - at;
                push[i] = k * touch[i] + c * x[3];
                pads[i] = touch[i] > 0.0 && push[i] > 0.0;
            }
        }
        let p = &self.pieces[Side { spring, pads }.index()];
        if !p.slow_enough {
            return None;
        }
        let next: [f64; 4] = std::array::from_fn(|i| {
            let m = &p.map[i];
            (m[0] * x[0] + m[1] * x[1]) + (m[2] * x[2] + m[3] * x[3]) + (p.input[i] * u_nm + p.offset[i])
        });
        // A deciding switch keeps its sign at both ends with the margin; r0 and r1 are its rates.
        let t = self.period_s;
        let keeps = |g0: f64, g1: f64, r0: f64, r1: f64| {
            let margin = 2.0 * (g1 - g0).abs() + t * (r0.abs() + r1.abs());
            g0.abs() > margin && g1.abs() > margin
        };
        if half > 0.0 {
            // Taut above: d - b > 0; slack below: d + b < 0; the dead band between both.
            let (d1, r0, r1) = (next[0] - next[2], x[1] - x[3], next[1] - next[3]);
            if !(keeps(d - half, d1 - half, r0, r1) && keeps(d + half, d1 + half, r0, r1)) {
                return None;
            }
        }
        if let Some(pad) = &s.pads {
            let q2dd = |x: &[f64; 4]| (p.a3[0] * x[0] + p.a3[1] * x[1]) + (p.a3[2] * x[2] + p.a3[3] * x[3]) + p.c3;
            let (dd0, dd1) = (q2dd(x), q2dd(&next));
            for i in 0..2 {
                let (at, k, c) = pad[i];
                let touch1 = next[2] - at;
                let push1 = k * touch1 + c * next[3];
                let touch_keeps = || keeps(touch[i], touch1, x[3], next[3]);
                let push_keeps = || keeps(push[i], push1, k * x[3] + c * dd0, k * next[3] + c * dd1);
                // Pushing: both must stay positive. Not pushing: the one not positive stays so.
                let ok = match (touch[i] > 0.0, push[i] > 0.0) {
                    (true, true) => touch_keeps() && push_keeps(),
                    (true, false) => push_keeps(),
                    (false, _) => touch_keeps(),
                };
                if !ok {
                    return None;
                }
            }
        }
        Some(next)
    }
}

/// The closed-form period of one piece: `substeps` RK4 substeps.
fn piece(s: &AffineShape, side: Side, period_s: f64, substeps: u32) -> Piece {
    let h = period_s / substeps.max(1) as f64;
    let k = if side.spring == 1 { 0.0 } else { s.k_nm_per_rad };
    // The spring torque is k (q1 - q2 - shift): shift b taut above, -b slack below.
    let shift = match side.spring {
        2 => s.half_backlash_rad,
        0 => -s.half_backlash_rad,
        _ => 0.0,
    };
    let (mut kc, mut cc, mut kat) = (0.0, 0.0, 0.0);
    if let Some(pads) = &s.pads {
        for (i, &(at, kp, cp)) in pads.iter().enumerate() {
            if side.pads[i] {
                kc += kp;
                cc += cp;
                kat += kp * at;
            }
        }
    }
    #[rustfmt::skip]
    let a = Matrix4::new(
        0.0, 1.0, 0.0, 0.0,
        -k * s.inv_m1, -s.b1_nms_per_rad * s.inv_m1, k * s.inv_m1, 0.0,
        0.0, 0.0, 0.0, 1.0,
        k * s.inv_m2, 0.0, -(k + kc) * s.inv_m2, -(s.b2_nms_per_rad + cc) * s.inv_m2,
    );
    let b = Vector4::new(0.0, s.inv_m1, 0.0, 0.0);
    let c = Vector4::new(0.0, k * shift * s.inv_m1, 0.0, (-k * shift + kat) * s.inv_m2);
    let ha = a * h;
    let i = Matrix4::identity();
    let ha2 = ha * ha;
    let ha3 = ha2 * ha;
    let r = i + ha + ha2 / 2.0 + ha3 / 6.0 + ha3 * ha / 24.0;
    let p = (i + ha / 2.0 + ha2 / 6.0 + ha3 / 24.0) * h;
    let (mut map, mut sum) = (i, Matrix4::zeros());
    for _ in 0..substeps.max(1) {
        sum += map;
        map = r * map;
    }
    let rows = |m: &Matrix4<f64>| std::array::from_fn(|row| std::array::from_fn(|col| m[(row, col)]));
    Piece {
        map: rows(&map),
        input: (sum * p * b).into(),
        offset: (sum * p * c).into(),
        a3: [a[(3, 0)], a[(3, 1)], a[(3, 2)], a[(3, 3)]],
        c3: c[3],
        slow_enough: a.complex_eigenvalues().iter().fold(0.0, |r: f64, l| r.max(l.norm())) * period_s <= 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(metal_nm_per_rad: f64) -> AffineShape {
        AffineShape {
            k_nm_per_rad: 0.14,
            half_backlash_rad: 0.0,
            b1_nms_per_rad: 1.18e-4,
            b2_nms_per_rad: 9.85e-5,
            inv_m1: 1.0 / 2.2e-6,
            inv_m2: 1.0 / 4e-6,
            pads: Some([(0.0, 0.2, 2e-4), (0.02, metal_nm_per_rad, 5e-4)]),
        }
    }

    #[test]
    fn a_piece_whose_fastest_mode_swings_within_a_period_is_never_closed_form() {
        let pushing_metal = |p: &Pieces| p.pieces[Side { spring: 2, pads: [true, true] }.index()].slow_enough;
        // The default stop: 1155 rad/s, 0.58 rad a period.
        assert!(Pieces::new(shape(5.0), 5e-4, 8).pieces.iter().all(|p| p.slow_enough));
        // 606 N m/rad: 12 300 rad/s, about a whole swing a period.
        let stiff = Pieces::new(shape(606.0), 5e-4, 8);
        assert!(!pushing_metal(&stiff));
        let pressed = [0.021, 0.0, 0.021, 0.0];
        assert_eq!(stiff.period(&pressed, 0.0), None);
        // The link off both pads is as slow as ever.
        assert!(stiff.pieces[Side { spring: 2, pads: [false, false] }.index()].slow_enough);
    }
}
