//! Small discrete filters shared by sensing and the baseline controllers.

/// First-order low-pass `y' = w (x - y)`, discretised exactly for an input
/// held over each sample. No allocation, no clock: `step` advances one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    alpha: f64,
    y: f64,
}

impl LowPass {
    /// A low-pass with cut-off `cutoff_hz` at sample period `period_s`;
    /// `cutoff_hz <= 0` or non-finite means no filtering (pass-through).
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        let alpha = if cutoff_hz > 0.0 && cutoff_hz.is_finite() {
            (-2.0 * std::f64::consts::PI * cutoff_hz * period_s).exp()
        } else {
            0.0
        };
        Self { alpha, y: 0.0 }
    }

    /// Feed one input sample and return the filtered output.
    pub fn step(&mut self, x: f64) -> f64 {
        self.y = self.alpha * self.y + (1.0 - self.alpha) * x;
        self.y
    }

    /// Current output.
    pub fn value(&self) -> f64 {
        self.y
    }

    /// Set the output (and so the filter state) to `y`.
    pub fn reset(&mut self, y: f64) {
        self.y = y;
    }
}

/// Corner of the high-pass that extracts the "noise" part of the torque
/// command u, Hz (three cascaded first-order sections: a 5 Hz signal leaks
/// through at 1.3e-4). The metrics of a run and the dashboard both use it.
pub const U_NOISE_CUTOFF_HZ: f64 = 100.0;

/// Third-order high-pass: the input minus three cascaded [`LowPass`]
/// sections, each taking the previous section's remainder; seeded with
/// the first sample (no start-up transient from zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighPass3 {
    sections: [LowPass; 3],
    seeded: bool,
}

impl HighPass3 {
    /// A high-pass with corner `cutoff_hz` at sample period `period_s`.
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        Self { sections: [LowPass::new(cutoff_hz, period_s); 3], seeded: false }
    }

    /// Feed one sample and return the high-passed output.
    pub fn step(&mut self, x: f64) -> f64 {
        let mut v = x;
        for lp in self.sections.iter_mut() {
            if !self.seeded {
                lp.reset(v);
            }
            v -= lp.step(v);
        }
        self.seeded = true;
        v
    }
}

/// A velocity from consecutive position samples: the backward difference
/// over the sample period, low-passed (the first sample gives zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilteredDifference {
    low_pass: LowPass,
    period_s: f64,
    previous: Option<f64>,
}

impl FilteredDifference {
    /// Samples `period_s` apart, low-passed at `cutoff_hz` (<= 0: none).
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        Self { low_pass: LowPass::new(cutoff_hz, period_s), period_s, previous: None }
    }

    /// Feed the position `q` of this sample; the filtered velocity (units of q per s).
    pub fn step(&mut self, q: f64) -> f64 {
        let previous = self.previous.replace(q).unwrap_or(q);
        self.low_pass.step((q - previous) / self.period_s)
    }
}

/// Quintic smooth step on `[0, 1]`: value, first and second derivative with
/// respect to `tau`. Zero slope and curvature at both ends.
pub fn smoothstep5(tau: f64) -> (f64, f64, f64) {
    if tau <= 0.0 {
        (0.0, 0.0, 0.0)
    } else if tau >= 1.0 {
        (1.0, 0.0, 0.0)
    } else {
        let t2 = tau * tau;
        let t3 = t2 * tau;
        (
            t3 * (10.0 - 15.0 * tau + 6.0 * t2),
            30.0 * t2 * (1.0 - 2.0 * tau + t2),
            60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn low_pass_converges_to_dc_and_passes_through_when_off() {
        let mut lp = LowPass::new(50.0, 5e-4);
        for _ in 0..2000 {
            lp.step(2.0);
        }
        assert!((lp.value() - 2.0).abs() < 1e-9);
        let mut off = LowPass::new(0.0, 5e-4);
        assert_eq!(off.step(3.5), 3.5);
    }

    #[test]
    fn smoothstep_derivatives_match_finite_differences() {
        let h = 1e-6;
        for &tau in &[0.1, 0.33, 0.5, 0.9] {
            let (v0, d0, _) = smoothstep5(tau - h);
            let (v1, d1, _) = smoothstep5(tau + h);
            let (_, d, dd) = smoothstep5(tau);
            assert!(((v1 - v0) / (2.0 * h) - d).abs() < 1e-6);
            assert!(((d1 - d0) / (2.0 * h) - dd).abs() < 1e-5);
        }
    }
}
