//! How the disturbance goes on while no complete estimate comes (the
//! observer is late or lost, or drive-io runs on the horizon): from the
//! complete estimates of the last cycles, for `i` cycles ahead.
//!
//! Two ways (`controller.extrapolation`):
//! - `derivatives`: the observer's own model, `d + iT d' + (iT)^2/2 d''`
//!   (docs/design/control.md section 2);
//! - `fit` (default): a least-squares line through the last
//!   `controller.fit_window_cycles` estimates of d1^ and d2^; its slope is
//!   d2^', d2^'' is zero.
//!
//! Why `fit`: with 16-bit encoders and noise, the DOb's derivative
//! estimates are dominated by noise (at g = 500 rad/s, sd of d2^'' about
//! 30 N m/s^2), and `(iT)^2/2 d''` amplifies it. Measured against the true
//! contact torque, 12 cycles ahead (`tests/degradation.rs`): RMS error
//! of `derivatives` 1.9 / 1.9 / 1.2 mN m on sine-1hz / sine-5hz / steps, of
//! a 32-cycle `fit` 0.06 / 0.18 / 0.04 mN m (16 cycles: 0.17 / 0.20 / 0.11).

use std::cell::Cell;

use sea_core::config::Extrapolation;
use sea_core::limits::{FIT_WINDOW_MAX_CYCLES, FIT_WINDOW_MIN_CYCLES};
use sea_core::model::DisturbanceTorques;

/// A fit's lines for (d1, d2): each (value at the newest estimate, N m; slope, N m/s).
type Lines = ((f64, f64), (f64, f64));

/// Estimates a fit can hold, cycles.
pub const FIT_CAPACITY: usize = FIT_WINDOW_MAX_CYCLES as usize;

/// The recent complete estimates and what they say about the next cycles.
#[derive(Debug, Clone)]
pub struct DisturbanceHistory {
    how: Extrapolation,
    window: usize,
    period_s: f64,
    /// Ring of (cycle, d1^, d2^), newest at `head - 1`.
    ring: [(u64, f64, f64); FIT_CAPACITY],
    head: usize,
    len: usize,
    /// The newest complete estimate (derivatives included) and its cycle.
    last: Option<(u64, DisturbanceTorques)>,
    /// The fit's lines at the newest estimate, computed on the first ask
    /// after a push (the horizon asks for dozens of cycles ahead every
    /// cycle; a cycle with a fresh estimate and no horizon asks for none).
    fitted: Cell<Option<Lines>>,
}

impl DisturbanceHistory {
    /// An empty history; `window` estimates (`FIT_WINDOW_MIN_CYCLES..=FIT_CAPACITY`) for the fit.
    pub fn new(how: Extrapolation, window: usize, period_s: f64) -> Self {
        Self {
            how,
            window: window.clamp(FIT_WINDOW_MIN_CYCLES as usize, FIT_CAPACITY),
            period_s,
            ring: [(0, 0.0, 0.0); FIT_CAPACITY],
            head: 0,
            len: 0,
            last: None,
            fitted: Cell::new(None),
        }
    }

    /// Forget everything (a re-seed).
    pub fn clear(&mut self) {
        self.len = 0;
        self.last = None;
    }

    /// The complete estimate of cycle `seq`.
    pub fn push(&mut self, seq: u64, d: DisturbanceTorques) {
        self.ring[self.head] = (seq, d.d1_nm, d.d2_nm);
        self.head = (self.head + 1) % FIT_CAPACITY;
        self.len = (self.len + 1).min(FIT_CAPACITY);
        self.last = Some((seq, d));
        self.fitted.set(None);
    }

    /// The cycle of the newest complete estimate.
    pub fn newest_seq(&self) -> Option<u64> {
        self.last.map(|(s, _)| s)
    }

    /// The disturbance at cycle `seq` (after the newest estimate), if there is any estimate.
    pub fn at(&self, seq: u64) -> Option<DisturbanceTorques> {
        let (newest, d) = self.last?;
        let dt = seq.saturating_sub(newest) as f64 * self.period_s;
        match self.how {
            Extrapolation::Derivatives => Some(DisturbanceTorques {
                d1_nm: d.d1_nm,
                d2_nm: d.d2_nm + dt * d.d2_dot_nm_s + 0.5 * dt * dt * d.d2_ddot_nm_s2,
                d2_dot_nm_s: d.d2_dot_nm_s + dt * d.d2_ddot_nm_s2,
                d2_ddot_nm_s2: d.d2_ddot_nm_s2,
            }),
            Extrapolation::Fit => {
                let ((l1, s1), (l2, s2)) = self.fitted.get().unwrap_or_else(|| {
                    let lines = self.fit(newest);
                    self.fitted.set(Some(lines));
                    lines
                });
                Some(DisturbanceTorques {
                    d1_nm: l1 + s1 * dt,
                    d2_nm: l2 + s2 * dt,
                    d2_dot_nm_s: s2,
                    d2_ddot_nm_s2: 0.0,
                })
            }
        }
    }

    /// Least-squares lines through the last `window` (d1, d2): for each,
    /// (value at cycle `at`, slope per second).
    fn fit(&self, at: u64) -> Lines {
        let n = self.len.min(self.window);
        // Newest first; time relative to `at`, s (keeps the sums well conditioned).
        let mut t = [0.0; FIT_CAPACITY];
        let mut v1 = [0.0; FIT_CAPACITY];
        let mut v2 = [0.0; FIT_CAPACITY];
        for j in 0..n {
            let (seq, d1, d2) = self.ring[(self.head + FIT_CAPACITY - 1 - j) % FIT_CAPACITY];
            t[j] = -(at.saturating_sub(seq) as f64) * self.period_s;
            v1[j] = d1;
            v2[j] = d2;
        }
        let (t, nf) = (&t[..n], n as f64);
        let mean_t = t.iter().sum::<f64>() / nf;
        let stt: f64 = t.iter().map(|t| (t - mean_t).powi(2)).sum();
        let line = |v: &[f64]| {
            let mean_v = v.iter().sum::<f64>() / nf;
            let slope = if stt > 0.0 {
                t.iter().zip(v).map(|(t, v)| (t - mean_t) * (v - mean_v)).sum::<f64>() / stt
            } else {
                0.0
            };
            (mean_v - slope * mean_t, slope)
        };
        (line(&v1[..n]), line(&v2[..n]))
    }
}
