//! What the DOb bandwidth costs, live: over the last [`WINDOW_S`], the RMS
//! force error (F_des against the measured spring torque), the u noise
//! (the torque command high-passed as in the run metrics) and the size of
//! the disturbance estimate (RMS of the larger of |d1^| and |d2^|). Pure:
//! states and commands go in, every cycle.

use std::collections::VecDeque;

use sea_core::filter::{HighPass3, U_NOISE_CUTOFF_HZ};

/// The window the figures cover, s.
pub const WINDOW_S: f64 = 2.0;

/// The rolling figures.
#[derive(Debug, Clone)]
pub struct TradeOff {
    capacity: usize,
    error_nm: VecDeque<f64>,
    noise_nm: VecDeque<f64>,
    disturbance_nm: VecDeque<f64>,
    high_pass: HighPass3,
    period_s: f64,
    /// The measured force of the newest state, with its cycle.
    measured: Option<(u64, f64)>,
}

fn push(q: &mut VecDeque<f64>, capacity: usize, v: f64) {
    if v.is_finite() {
        if q.len() == capacity {
            q.pop_front();
        }
        q.push_back(v);
    }
}

fn rms(q: &VecDeque<f64>) -> Option<f64> {
    (!q.is_empty()).then(|| (q.iter().map(|v| v * v).sum::<f64>() / q.len() as f64).sqrt())
}

impl TradeOff {
    /// Figures at sample period `period_s`, s.
    pub fn new(period_s: f64) -> Self {
        let capacity = (WINDOW_S / period_s).round().max(1.0) as usize;
        Self {
            capacity,
            error_nm: VecDeque::with_capacity(capacity),
            noise_nm: VecDeque::with_capacity(capacity),
            disturbance_nm: VecDeque::with_capacity(capacity),
            high_pass: HighPass3::new(U_NOISE_CUTOFF_HZ, period_s),
            period_s,
            measured: None,
        }
    }

    /// Forget everything (drive-io restarted).
    pub fn clear(&mut self) {
        *self = Self::new(self.period_s);
    }

    /// The state of cycle `seq` measured the spring torque `f_meas_nm`, N m.
    pub fn on_state(&mut self, seq: u64, f_meas_nm: f64) {
        self.measured = Some((seq, f_meas_nm));
    }

    /// The command of cycle `seq`: its F_des, u and disturbance estimate (d1^, d2^), N m.
    pub fn on_command(&mut self, seq: u64, f_des_nm: f64, u_nm: f64, d1_nm: f64, d2_nm: f64) {
        if let Some((s, f)) = self.measured {
            if s == seq {
                push(&mut self.error_nm, self.capacity, f_des_nm - f);
            }
        }
        let noise = self.high_pass.step(u_nm);
        push(&mut self.noise_nm, self.capacity, noise);
        push(&mut self.disturbance_nm, self.capacity, d1_nm.abs().max(d2_nm.abs()));
    }

    /// RMS force error over the window, N m.
    pub fn rms_error_nm(&self) -> Option<f64> {
        rms(&self.error_nm)
    }

    /// RMS u noise over the window, N m.
    pub fn u_noise_nm(&self) -> Option<f64> {
        rms(&self.noise_nm)
    }

    /// RMS size of the disturbance estimate over the window, N m.
    pub fn disturbance_nm(&self) -> Option<f64> {
        rms(&self.disturbance_nm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figures_cover_the_last_two_seconds_only() {
        let mut t = TradeOff::new(5e-4);
        for k in 0..8000u64 {
            // First 2 s: 1 mN m of error; then none. A constant u has no noise.
            let error = if k < 4000 { 1e-3 } else { 0.0 };
            t.on_state(k, 0.007 - error);
            t.on_command(k, 0.007, 0.01, 2e-3, -3e-3);
        }
        assert_eq!(t.rms_error_nm(), Some(0.0), "the window moved past the error");
        assert!(t.u_noise_nm().unwrap() < 1e-12);
        assert!((t.disturbance_nm().unwrap() - 3e-3).abs() < 1e-15);
        let mut t = TradeOff::new(5e-4);
        assert_eq!(t.rms_error_nm(), None);
        t.on_state(1, 0.006);
        t.on_command(2, 0.007, 0.0, 0.0, 0.0);
        assert_eq!(t.rms_error_nm(), None, "a command of another cycle is not compared");
        t.on_state(3, 0.006);
        t.on_command(3, 0.007, 0.0, 0.0, 0.0);
        assert!((t.rms_error_nm().unwrap() - 1e-3).abs() < 1e-15);
    }
}
