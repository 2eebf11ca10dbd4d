//! Simulated sensors: encoder quantisation, seeded white noise and velocities
//! from filtered backward differences.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use sea_core::config::{EncoderConfig, VelocitySource};
use sea_core::filter::FilteredDifference;
use sea_core::State;

/// Encoders of motor and link with noise and velocity estimation.
#[derive(Debug, Clone)]
pub struct Sensors {
    motor_resolution_rad: f64,
    link_resolution_rad: f64,
    noise: Option<Normal<f64>>,
    rng: ChaCha8Rng,
    velocity: VelocitySource,
    v1: FilteredDifference,
    v2: FilteredDifference,
}

fn resolution(counts_per_rev: u32) -> f64 {
    if counts_per_rev == 0 {
        0.0
    } else {
        2.0 * std::f64::consts::PI / counts_per_rev as f64
    }
}

fn quantise(q: f64, resolution: f64) -> f64 {
    if resolution > 0.0 {
        (q / resolution).round() * resolution
    } else {
        q
    }
}

impl Sensors {
    /// Sensors sampled every `period_s`.
    pub fn new(config: &EncoderConfig, period_s: f64) -> Self {
        Self {
            motor_resolution_rad: resolution(config.motor_counts_per_rev),
            link_resolution_rad: resolution(config.link_counts_per_rev),
            noise: (config.noise_std_rad > 0.0).then(|| Normal::new(0.0, config.noise_std_rad).ok()).flatten(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            velocity: config.velocity,
            v1: FilteredDifference::new(config.velocity_filter_hz, period_s),
            v2: FilteredDifference::new(config.velocity_filter_hz, period_s),
        }
    }

    /// Angular resolution of the motor and link encoders, rad (0 = ideal).
    pub fn resolution_rad(&self) -> (f64, f64) {
        (self.motor_resolution_rad, self.link_resolution_rad)
    }

    fn noise(&mut self) -> f64 {
        match &self.noise {
            Some(n) => n.sample(&mut self.rng),
            None => 0.0,
        }
    }

    /// Sample the sensors on the true state (call once per control sample).
    pub fn measure(&mut self, truth: &State) -> State {
        let q1 = quantise(truth.q1_rad + self.noise(), self.motor_resolution_rad);
        let q2 = quantise(truth.q2_rad + self.noise(), self.link_resolution_rad);
        let (dq1, dq2) = match self.velocity {
            VelocitySource::Exact => (truth.dq1_rad_s + self.noise(), truth.dq2_rad_s + self.noise()),
            VelocitySource::FilteredDifference => (self.v1.step(q1), self.v2.step(q2)),
        };
        State { q1_rad: q1, dq1_rad_s: dq1, q2_rad: q2, dq2_rad_s: dq2 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::Config;

    #[test]
    fn quantisation_noise_and_velocity() {
        let mut c = Config::default().plant.encoder;
        c.noise_std_rad = 0.0;
        let mut s = Sensors::new(&c, 5e-4);
        let res = s.resolution_rad().0;
        assert!((res - 2.0 * std::f64::consts::PI / 65536.0).abs() < 1e-15);
        // A constant-velocity ramp: measured angle within half a count, velocity converges.
        let v = 2.0;
        let mut last = State::default();
        for k in 0..2000 {
            let t = k as f64 * 5e-4;
            let truth = State { q1_rad: v * t, dq1_rad_s: v, q2_rad: 0.0, dq2_rad_s: 0.0 };
            last = s.measure(&truth);
            assert!((last.q1_rad - truth.q1_rad).abs() <= 0.5 * res + 1e-15);
        }
        assert!((last.dq1_rad_s - v).abs() < 0.05 * v, "{}", last.dq1_rad_s);
    }

    #[test]
    fn noise_is_seeded_and_reproducible() {
        let c = Config::default().plant.encoder;
        let truth = State { q1_rad: 0.1, ..State::default() };
        let a: Vec<_> = {
            let mut s = Sensors::new(&c, 5e-4);
            (0..50).map(|_| s.measure(&truth).q1_rad).collect()
        };
        let b: Vec<_> = {
            let mut s = Sensors::new(&c, 5e-4);
            (0..50).map(|_| s.measure(&truth).q1_rad).collect()
        };
        assert_eq!(a, b);
        assert!(a.iter().any(|&q| q != a[0]), "noise should move the reading");
    }
}
