//! The second-order state-space disturbance observer (DOb) of
//! docs/design/control.md section 2.
//!
//! It estimates `dis`, `dis'` and `dis''` in all four channels of
//! `x' = A x + B u - dis` from the measured state and the applied torque only.
//! The observer is linear and is discretised exactly (matrix exponential of the
//! augmented system): the torque is zero-order held, as the drive holds it.
//! What the exact discretisation cannot know is the state *between* two
//! samples; `state_hold` says how it is reconstructed:
//!
//! - `zoh`: held at the start value (the textbook choice; its error is a
//!   fictitious disturbance of ~1 mN m on a moving plant).
//! - `foh`: linear between the samples (~1e-5 N m).
//! - `model`: the nominal model itself, driven by the held torque and the
//!   current estimates (a disturbance polynomial of degree two, the observer's
//!   own assumption), plus a linear correction so that the reconstruction ends
//!   on the measured sample. This is exact whenever the model and the
//!   estimates are, so an undisturbed nominal plant gives estimates of zero to
//!   rounding, and the estimate error still decays with the designed poles.
//!
//! Internally the auxiliary vectors are scaled, `w1 = z1`, `w2 = z2/g`,
//! `w3 = z3/g^2`, so that the observer matrix has entries of order `g` and its
//! exponential stays accurate for any bandwidth. Vectors of 12 are ordered
//! `[w1 (4 channels), w2, w3]` and `[dis, dis', dis'']`.
//!
//! A step is allocation-free; only a bandwidth change recomputes the
//! discretisation.
//!
//! # Split-phase form (the process stack's critical path)
//!
//! Every hold is affine in the newest state `x(k)` and in the torque applied
//! over the last period `ū(k-1)`. Writing `C` for the output map (`dis^ =
//! w1 - 3g x`, `dis^' = g w2 - 3g^2 x`, `dis^'' = g^2 w3 - g^3 x`, i.e.
//! `est = C w - Lx x`) and `u_a` for any torque assumed in advance (the
//! commanded one):
//!
//! - `zoh`: `w(k) = Φ w + F0 x(k-1) + Fu ū`
//! - `foh`: `w(k) = Φ w + (F0 - R) x(k-1) + Fu ū + R x(k)`
//! - `model`: `w(k) = Φ w + (F0 - R Px) x(k-1) + (Fe - R Pe) est(k-1) + (Fu - R Pu) ū + R x(k)`
//!
//! so with `Nw = Fu` (zoh, foh) or `Fu - R Pu` (model), `Rw = 0` (zoh) or `R`
//! (foh, model), and `M = C Rw - Lx`, `N = C Nw`:
//!
//! `est(k) = p(k) + M (x(k) - x(k-1)) + N (ū(k-1) - u_a)`
//!
//! where `p(k)` is the estimate the update gives for `x(k) = x(k-1)` and
//! `ū = u_a`: it uses only data up to cycle k-1. This is the affine form
//! `p + M x(k) + N (ū - u_a)` of docs/design/control.md section 2 with `M x(k-1)` moved into `p`,
//! so that the completion adds small increments to an estimate-sized value
//! (rounding stays that of the sequential update whatever the angles are).
//!
//! [`DisturbanceObserver::predict`] computes `p(k)` one period early from
//! data up to cycle k-1; [`Completion::estimate`] adds the two products (the
//! controller does this with `x(k)`); [`DisturbanceObserver::complete`]
//! brings the observer itself to cycle k. `M` and `N` depend only on g, T,
//! the hold and the nominal model. The result equals the sequential
//! [`DisturbanceObserver::update`] to rounding, for any `u_a`.

use nalgebra::{DMatrix, Matrix4, SMatrix, Vector4};
use sea_core::config::{ObserverConfig, StateHold};
use sea_core::discretize::sample_polynomial;
use sea_core::{Estimate, NominalModel, State};

use crate::split::{stack, Completion, Prediction, V12, V16};
use crate::ObserverError;

type M16x4 = SMatrix<f64, 16, 4>;
type M12 = SMatrix<f64, 12, 12>;
type M12x4 = SMatrix<f64, 12, 4>;
type M4x12 = SMatrix<f64, 4, 12>;

/// A 12x12 matrix of 3x3 blocks that are each diagonal (4x4): the shape of
/// `exp(F3 t) (x) I4`, the observer's own dynamics. Its product takes the
/// 36 entries that can be non-zero, in the order a dense product adds them:
/// the dense product's result for finite values (a zero's sign aside).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct BlockDiagonal([[[f64; 4]; 3]; 3]);

impl BlockDiagonal {
    /// `m` in this shape, if every entry outside the blocks' diagonals is zero.
    fn of(m: &M12) -> Option<Self> {
        let off = (0..12).flat_map(|r| (0..12).map(move |c| (r, c))).filter(|(r, c)| r % 4 != c % 4);
        if off.into_iter().any(|(r, c)| m[(r, c)] != 0.0) {
            return None;
        }
        Some(Self(std::array::from_fn(|i| std::array::from_fn(|j| std::array::from_fn(|c| m[(4 * i + c, 4 * j + c)])))))
    }

    fn mul(&self, w: &V12) -> V12 {
        V12::from_fn(|r, _| {
            let (i, c) = (r / 4, r % 4);
            let b = &self.0[i];
            b[0][c] * w[c] + b[1][c] * w[4 + c] + b[2][c] * w[8 + c]
        })
    }
}

/// The matrices of one sampled update, recomputed when g changes.
#[derive(Debug, Clone, Default)]
struct Update {
    /// w(k) = phi_w w(k-1) + ... (the observer's own dynamics).
    phi_w: M12,
    /// `phi_w` in its block-diagonal shape, when it has it (always, to rounding zeros).
    phi_w_blocks: Option<BlockDiagonal>,
    /// Response of w to the state at the start of the sample (held, or as the model moves it).
    from_x0: M12x4,
    /// Response of w to the torque over the sample.
    from_u: V12,
    /// Response of w to a linear-in-time state term ending at `Δx` (foh and model correction).
    ramp: M12x4,
    /// Model mode: response of w to the estimates at the start (through the reconstructed x).
    from_est: M12,
    /// Model mode: predicted x(k) = pred_x x0 + pred_est est + pred_u u.
    pred_x: Matrix4<f64>,
    pred_est: M4x12,
    pred_u: Vector4<f64>,
    /// Split form `Nw`: how the applied torque moves w(k).
    split_u: V12,
    /// Split form `Rw`: how the newest state moves w(k).
    split_x1: M12x4,
}

/// The second-order DOb of docs/design/control.md section 2.
#[derive(Debug, Clone)]
pub struct DisturbanceObserver {
    a: Matrix4<f64>,
    b: Vector4<f64>,
    period_s: f64,
    hold: StateHold,
    max_bandwidth_rad_s: f64,
    g: f64,
    m: Update,
    /// Scaled auxiliary state `[w1, w2, w3]`.
    w: V12,
    x_prev: Vector4<f64>,
    estimate: Estimate,
    /// `w_pred` of the next cycle and the torque it assumed, after [`DisturbanceObserver::predict`].
    pending: Option<(V12, f64)>,
}

fn block<const R: usize, const C: usize>(e: &DMatrix<f64>, r: usize, c: usize) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|i, j| e[(r + i, c + j)])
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
            m: Update::default(),
            w: V12::zeros(),
            x_prev: Vector4::zeros(),
            estimate: Estimate::default(),
            pending: None,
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
        self.estimate = Estimate::default();
        self.pending = None;
        self.seed_from_estimate();
    }

    /// Change the bandwidth bumplessly: the estimates `dis^, dis^', dis^''` are
    /// kept and the auxiliary state re-seeded with the new gains.
    pub fn set_bandwidth(&mut self, g: f64) -> Result<(), ObserverError> {
        if !sea_core::limits::dob_bandwidth_ok(g, self.max_bandwidth_rad_s) {
            return Err(ObserverError::Bandwidth { value: g, max: self.max_bandwidth_rad_s });
        }
        self.g = g;
        self.m = self.discretise();
        // A prediction made with the old gains no longer fits the auxiliary state.
        self.pending = None;
        self.seed_from_estimate();
        Ok(())
    }

    /// Observer gains as scaled rows: `S_i = alpha_i r - beta_i x`, `r = A x + B u + L1 x`.
    fn alpha_beta(&self) -> ([f64; 3], [f64; 3]) {
        let g = self.g;
        ([3.0 * g, 3.0 * g, g], [3.0 * g * g, g * g, 0.0])
    }

    /// `(G_x, G_u)`: how x and u drive w' (12x4 and 12x1).
    fn input_matrices(&self) -> (M12x4, V12) {
        let (alpha, beta) = self.alpha_beta();
        let ar = self.a + Matrix4::identity() * (3.0 * self.g);
        let mut gx = M12x4::zeros();
        let mut gu = V12::zeros();
        for i in 0..3 {
            gx.fixed_view_mut::<4, 4>(4 * i, 0).copy_from(&(ar * alpha[i] - Matrix4::identity() * beta[i]));
            gu.fixed_view_mut::<4, 1>(4 * i, 0).copy_from(&(self.b * alpha[i]));
        }
        (gx, gu)
    }

    fn discretise(&self) -> Update {
        let g = self.g;
        let t = self.period_s;
        let f3 = [[-3.0 * g, g, 0.0], [-3.0 * g, 0.0, g], [-g, 0.0, 0.0]];
        let (gx, gu) = self.input_matrices();
        // The observer alone: w' = F w + [G_x G_u] [x; u] (F = F3 (x) I4), exact for
        // an input that is constant plus a ramp over the sample.
        let mut fw = DMatrix::<f64>::zeros(12, 12);
        for i in 0..3 {
            for j in 0..3 {
                for c in 0..4 {
                    fw[(4 * i + c, 4 * j + c)] = f3[i][j];
                }
            }
        }
        let mut gxu = DMatrix::<f64>::zeros(12, 5);
        gxu.view_mut((0, 0), (12, 4)).copy_from(&gx);
        gxu.view_mut((0, 4), (12, 1)).copy_from(&gu);
        let (phi, gam) = sample_polynomial(&fw, &gxu, t, 1);
        let phi_w = block::<12, 12>(&phi, 0, 0);
        let mut m = Update {
            phi_w,
            phi_w_blocks: BlockDiagonal::of(&phi_w),
            from_x0: block::<12, 4>(&gam[0], 0, 0),
            from_u: block::<12, 1>(&gam[0], 0, 4),
            ramp: block::<12, 4>(&gam[1], 0, 0),
            ..Update::default()
        };
        if self.hold == StateHold::Model {
            // Joint system over one sample, u constant: the model state x, the
            // disturbance chain d (dis, dis', dis''; dis''' = 0) and w.
            // States [x 0..4, d 4..16, w 16..28, u 28]. The couplings into w are
            // scaled down by `c` so that they do not inflate the exponential's
            // norm; everything they produce is linear in them.
            let c = (gx.abs().max() * t).max(1.0);
            let mut j = DMatrix::<f64>::zeros(29, 29);
            j.view_mut((0, 0), (4, 4)).copy_from(&self.a);
            j.view_mut((0, 4), (4, 4)).copy_from(&(-Matrix4::<f64>::identity()));
            j.view_mut((0, 28), (4, 1)).copy_from(&self.b);
            j.view_mut((4, 8), (8, 8)).fill_with_identity();
            j.view_mut((16, 16), (12, 12)).copy_from(&fw);
            j.view_mut((16, 0), (12, 4)).copy_from(&(gx / c));
            j.view_mut((16, 28), (12, 1)).copy_from(&(gu / c));
            let e = (j * t).exp();
            m.pred_x = block::<4, 4>(&e, 0, 0);
            m.pred_est = block::<4, 12>(&e, 0, 4);
            m.pred_u = block::<4, 1>(&e, 0, 28);
            m.from_x0 = block::<12, 4>(&e, 16, 0) * c;
            m.from_est = block::<12, 12>(&e, 16, 4) * c;
            m.from_u = block::<12, 1>(&e, 16, 28) * c;
        }
        (m.split_u, m.split_x1) = match self.hold {
            StateHold::Zoh => (m.from_u, M12x4::zeros()),
            StateHold::Foh => (m.from_u, m.ramp),
            StateHold::Model => (m.from_u - m.ramp * m.pred_u, m.ramp),
        };
        m
    }

    /// The output map `C` (scaled w to estimates) as a 12-vector of row factors.
    fn output_scale(&self) -> V12 {
        let g = self.g;
        V12::from_fn(|i, _| [1.0, g, g * g][i / 4])
    }

    /// `M` and `N` of the split form at the current bandwidth.
    pub fn completion(&self) -> Completion {
        let c = self.output_scale();
        let g = self.g;
        let lx = [3.0 * g, 3.0 * g * g, g * g * g];
        let mut m = M16x4::zeros();
        let mut n = V16::zeros();
        for i in 0..12 {
            for j in 0..4 {
                m[(i, j)] = self.m.split_x1[(i, j)] * c[i];
            }
            m[(i, i % 4)] -= lx[i / 4];
            n[i] = self.m.split_u[i] * c[i];
        }
        Completion { bandwidth_rad_s: g, m, n, state: false }
    }

    /// Phase one of the split form: from everything up to the last cycle and
    /// the torque `u_assumed_nm` assumed for the coming period (the command),
    /// the estimate the next cycle would have if the state did not move;
    /// [`Self::complete`] (or a [`Completion`]) then adds the measured state.
    pub fn predict(&mut self, u_assumed_nm: f64) -> Result<Prediction, ObserverError> {
        if !u_assumed_nm.is_finite() {
            return Err(ObserverError::NonFinite);
        }
        let w_pred = self.step(None, u_assumed_nm);
        self.pending = Some((w_pred, u_assumed_nm));
        let x_ref = self.x_prev;
        Ok(Prediction { estimate: self.output_of(&w_pred, &x_ref), x_ref: State::from_vector(&x_ref), u_assumed_nm })
    }

    /// Phase two: bring the observer to the cycle of `x` (measured now) with
    /// the torque applied over the last period. Equal to [`Self::update`] to
    /// rounding; without a prediction pending it is [`Self::update`].
    pub fn complete(&mut self, x: &State, u_applied_nm: f64) -> Result<&Estimate, ObserverError> {
        let Some((w_pred, u_assumed)) = self.pending.take() else {
            return self.update(x, u_applied_nm);
        };
        if !(x.is_finite() && u_applied_nm.is_finite()) {
            return Err(ObserverError::NonFinite);
        }
        let x1 = x.vector();
        self.w = w_pred + self.m.split_x1 * (x1 - self.x_prev) + self.m.split_u * (u_applied_nm - u_assumed);
        self.x_prev = x1;
        self.estimate = self.output(&x1);
        Ok(&self.estimate)
    }

    /// w(k) from w(k-1), x(k-1) and the estimate of k-1, for a newest state
    /// `x1` (None: x(k-1) itself, as a prediction assumes) and the torque `u`
    /// over the period (the sequential update).
    fn step(&self, x1: Option<&Vector4<f64>>, u: f64) -> V12 {
        let x0 = self.x_prev;
        let x1 = x1.unwrap_or(&x0);
        let m = &self.m;
        let own = m.phi_w_blocks.map_or_else(|| m.phi_w * self.w, |b| b.mul(&self.w));
        let mut w = own + m.from_x0 * x0 + m.from_u * u;
        match self.hold {
            StateHold::Zoh => {}
            // Without a newest state the ramp is zero, and adding it changes nothing.
            StateHold::Foh if x1 != &x0 => w += m.ramp * (x1 - x0),
            StateHold::Foh => {}
            StateHold::Model => {
                let est = stack(&self.estimate);
                w += m.from_est * est;
                let predicted = m.pred_x * x0 + m.pred_est * est + m.pred_u * u;
                w += m.ramp * (x1 - predicted);
            }
        }
        w
    }

    /// Advance one sample: `x` is the state measured now (sample k), `u_prev_nm`
    /// the torque applied over the last period (k-1 to k). Returns the estimate at k.
    pub fn update(&mut self, x: &State, u_prev_nm: f64) -> Result<&Estimate, ObserverError> {
        let x1 = x.vector();
        if !(x.is_finite() && u_prev_nm.is_finite()) {
            return Err(ObserverError::NonFinite);
        }
        self.pending = None;
        let w = self.step(Some(&x1), u_prev_nm);
        self.w = w;
        self.x_prev = x1;
        self.estimate = self.output(&x1);
        Ok(&self.estimate)
    }

    /// Estimates from the scaled state: `dis^ = z1 - L1 x` etc.
    fn output(&self, x: &Vector4<f64>) -> Estimate {
        self.output_of(&self.w, x)
    }

    /// Estimates of the scaled state `w` at state `x`.
    fn output_of(&self, w: &V12, x: &Vector4<f64>) -> Estimate {
        let g = self.g;
        Estimate {
            dis: w.fixed_rows::<4>(0) - x * (3.0 * g),
            dis_dot: w.fixed_rows::<4>(4) * g - x * (3.0 * g * g),
            dis_ddot: w.fixed_rows::<4>(8) * (g * g) - x * (g * g * g),
            state: None,
        }
    }

    /// `z_i = est_i + L_i x` at the last state, in scaled form.
    fn seed_from_estimate(&mut self) {
        let g = self.g;
        let x = self.x_prev;
        let e = &self.estimate;
        self.w.fixed_rows_mut::<4>(0).copy_from(&(e.dis + x * (3.0 * g)));
        self.w.fixed_rows_mut::<4>(4).copy_from(&((e.dis_dot + x * (3.0 * g * g)) / g));
        self.w.fixed_rows_mut::<4>(8).copy_from(&((e.dis_ddot + x * (g * g * g)) / (g * g)));
    }

    /// Spectral radius of the undriven update (x = 0, u = 0): the discrete
    /// estimate-error dynamics. For zoh/foh it is `exp(-g T)` exactly.
    pub fn error_dynamics_radius(&self) -> f64 {
        let d = M12::from_diagonal(&self.output_scale());
        let mut h = self.m.phi_w;
        if self.hold == StateHold::Model {
            h += (self.m.from_est - self.m.ramp * self.m.pred_est) * d;
        }
        h.complex_eigenvalues().iter().fold(0.0, |r, c| r.max(c.norm()))
    }
}

#[cfg(test)]
#[path = "dob_tests.rs"]
pub(crate) mod tests;
