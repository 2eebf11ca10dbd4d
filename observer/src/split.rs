//! The split-phase form both observers share: the [`Prediction`] made one
//! period early and the [`Completion`] that finishes it with the measured
//! state (docs/design/control.md section 2; the algebra is in [`crate::dob`]).

use nalgebra::{SMatrix, SVector};
use sea_core::{Estimate, State};

/// `[dis, dis', dis'']` of the four channels.
pub(crate) type V12 = SVector<f64, 12>;
/// `[dis, dis', dis'', x^]` of the four channels.
pub(crate) type V16 = SVector<f64, 16>;
type M16x4 = SMatrix<f64, 16, 4>;

/// The part of the next cycle's estimate known before its state is
/// measured: `p(k)` of the split form, the state it is relative to and the
/// torque it assumed for the last period.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Prediction {
    /// `p(k)`: `[dis^, dis^', dis^'']` if `x(k) = x_ref` and `ū(k-1) = u_a`.
    pub estimate: Estimate,
    /// `x(k-1)`, the state the prediction is relative to.
    pub x_ref: State,
    /// `u_a`: the torque assumed over the last period, N m.
    pub u_assumed_nm: f64,
}

/// `M` and `N` of the split form for one bandwidth (and the config's
/// observer, model and period): what completes a [`Prediction`] with the
/// measured state. Rows `[dis, dis', dis'', x^]`; the last four only when
/// the observer estimates the state (`state`).
#[derive(Debug, Clone, PartialEq)]
pub struct Completion {
    pub(crate) bandwidth_rad_s: f64,
    pub(crate) m: M16x4,
    pub(crate) n: V16,
    pub(crate) state: bool,
}

impl Completion {
    /// The bandwidth these matrices belong to, rad/s.
    pub fn bandwidth_rad_s(&self) -> f64 {
        self.bandwidth_rad_s
    }

    /// `est(k) = p(k) + M (x(k) - x_ref) + N (ū(k-1) - u_a)`: the estimate of
    /// cycle k from its prediction, the state measured at k and the torque
    /// applied over the last period, N m.
    pub fn estimate(&self, p: &Prediction, x: &State, u_applied_nm: f64) -> Estimate {
        let dx = x.vector() - p.x_ref.vector();
        let v = stack16(&p.estimate) + self.m * dx + self.n * (u_applied_nm - p.u_assumed_nm);
        unstack16(&v, self.state)
    }
}

/// `[dis, dis', dis'']` as one 12-vector.
pub(crate) fn stack(e: &Estimate) -> V12 {
    let mut v = V12::zeros();
    v.fixed_rows_mut::<4>(0).copy_from(&e.dis);
    v.fixed_rows_mut::<4>(4).copy_from(&e.dis_dot);
    v.fixed_rows_mut::<4>(8).copy_from(&e.dis_ddot);
    v
}

/// `[dis, dis', dis'', x^]` of an estimate as 16 rows (x^ zero without a state estimate).
pub(crate) fn stack16(e: &Estimate) -> V16 {
    let mut v = V16::zeros();
    v.fixed_rows_mut::<12>(0).copy_from(&stack(e));
    v.fixed_rows_mut::<4>(12).copy_from(&e.state.unwrap_or_default());
    v
}

/// The inverse of [`stack16`]; `state`: the last four rows are a state estimate.
pub(crate) fn unstack16(v: &V16, state: bool) -> Estimate {
    Estimate {
        dis: v.fixed_rows::<4>(0).into_owned(),
        dis_dot: v.fixed_rows::<4>(4).into_owned(),
        dis_ddot: v.fixed_rows::<4>(8).into_owned(),
        state: state.then(|| v.fixed_rows::<4>(12).into_owned()),
    }
}
