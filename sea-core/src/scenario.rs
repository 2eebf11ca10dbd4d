//! Force-reference scenarios with analytic first and second derivatives.
//!
//! A scenario is a pure function of time; it allocates only when built.

use std::f64::consts::PI;

use crate::config::{ScenarioConfig, ScenarioName};
use crate::filter::smoothstep5;
use crate::ForceRef;

/// A force reference `F_des(t)` with `F_des'` and `F_des''`.
#[derive(Debug, Clone, PartialEq)]
pub enum Scenario {
    /// Consecutive steps (the regulation experiment), optionally prefiltered.
    Steps(Steps),
    /// `offset + amplitude sin(2 pi f t)` with a smooth onset.
    Sine(Sine),
    /// A linear-frequency sweep around an offset, with a smooth onset.
    Chirp(Chirp),
    /// A periodic sum of sines around an offset, with a smooth onset.
    Multisine(Multisine),
}

/// Step sequence: level `i` is commanded from `i * hold_s` on.
#[derive(Debug, Clone, PartialEq)]
pub struct Steps {
    /// Levels, N m (the first step is from 0).
    pub levels_nm: Vec<f64>,
    /// Hold time per level, s.
    pub hold_s: f64,
    /// Bandwidth of the triple-pole prefilter, rad/s; 0 = raw steps (zero derivatives).
    pub prefilter_rad_s: f64,
}

/// Sinusoid `offset + amplitude sin(2 pi f t)`, faded in over `onset_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sine {
    /// Offset, N m.
    pub offset_nm: f64,
    /// Amplitude, N m.
    pub amplitude_nm: f64,
    /// Frequency, Hz.
    pub frequency_hz: f64,
    /// Duration of the quintic fade-in, s (0 = none).
    pub onset_s: f64,
}

/// Chirp `offset + amplitude sin(phi(t))`, frequency linear from `f0` to `f1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Chirp {
    /// Offset, N m.
    pub offset_nm: f64,
    /// Amplitude, N m.
    pub amplitude_nm: f64,
    /// Start frequency, Hz.
    pub f0_hz: f64,
    /// End frequency, Hz (reached at `sweep_s`).
    pub f1_hz: f64,
    /// Sweep duration, s.
    pub sweep_s: f64,
    /// Duration of the quintic fade-in, s.
    pub onset_s: f64,
}

/// One tone of a [`Multisine`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tone {
    /// Harmonic of the multisine's fundamental `1 / period_s`.
    pub harmonic: u32,
    /// Phase, rad.
    pub phase_rad: f64,
}

/// `offset + amplitude * scale * Σ sin(2 pi h_i t / period + phase_i)`, faded
/// in over `onset_s`: equal tone amplitudes, Schroeder phases (a low crest
/// factor), `scale` making the peak over a period exactly `amplitude_nm`.
#[derive(Debug, Clone, PartialEq)]
pub struct Multisine {
    /// Offset, N m.
    pub offset_nm: f64,
    /// Peak of the periodic part, N m.
    pub amplitude_nm: f64,
    /// Period, s.
    pub period_s: f64,
    /// The tones, by increasing harmonic.
    pub tones: Vec<Tone>,
    /// 1 / the peak of the unit-amplitude sum.
    pub scale: f64,
    /// Duration of the quintic fade-in, s.
    pub onset_s: f64,
}

impl Multisine {
    /// `n` tones log-spaced over the harmonics of `1 / period_s` from `f0_hz`
    /// (rounded up) to `f1_hz` (rounded down), merged where they round to
    /// the same harmonic.
    pub fn new(offset_nm: f64, amplitude_nm: f64, f0_hz: f64, f1_hz: f64, n: u32, period_s: f64, onset_s: f64) -> Self {
        let lo = (f0_hz * period_s - 1e-9).ceil().max(1.0);
        let hi = (f1_hz * period_s + 1e-9).floor().max(lo);
        let mut harmonics: Vec<u32> = (0..n.max(1))
            .map(|i| {
                let w = if n > 1 { f64::from(i) / f64::from(n - 1) } else { 0.0 };
                (lo.ln() + w * (hi.ln() - lo.ln())).exp().round() as u32
            })
            .collect();
        harmonics.dedup();
        let m = harmonics.len() as f64;
        let tones: Vec<Tone> = harmonics
            .iter()
            .enumerate()
            .map(|(i, &harmonic)| Tone { harmonic, phase_rad: -PI * (i as f64) * (i as f64 + 1.0) / m })
            .collect();
        let mut ms = Self { offset_nm, amplitude_nm, period_s, tones, scale: 1.0, onset_s };
        // The peak of the unit sum over one period, on a grid 16 times finer than its highest tone.
        let grid = (16 * harmonics.last().copied().unwrap_or(1)).max(4096);
        let peak = (0..grid).map(|j| ms.unit(period_s * j as f64 / grid as f64).0.abs()).fold(0.0, f64::max);
        ms.scale = if peak > 0.0 { 1.0 / peak } else { 1.0 };
        ms
    }

    /// Tone frequencies, Hz.
    pub fn frequencies_hz(&self) -> impl Iterator<Item = f64> + '_ {
        self.tones.iter().map(|t| f64::from(t.harmonic) / self.period_s)
    }

    /// The unit-amplitude sum and its first two derivatives at `t`.
    fn unit(&self, t: f64) -> (f64, f64, f64) {
        let w0 = 2.0 * PI / self.period_s;
        let mut v = (0.0, 0.0, 0.0);
        for tone in &self.tones {
            let w = w0 * f64::from(tone.harmonic);
            let (sn, cs) = (w * t + tone.phase_rad).sin_cos();
            v = (v.0 + sn, v.1 + w * cs, v.2 - w * w * sn);
        }
        v
    }
}

impl Scenario {
    /// Build the scenario a validated config names.
    pub fn from_config(c: &ScenarioConfig) -> Self {
        let sine = |f| {
            Scenario::Sine(Sine {
                offset_nm: c.offset_nm,
                amplitude_nm: c.amplitude_nm,
                frequency_hz: f,
                onset_s: c.onset_s,
            })
        };
        match c.name {
            ScenarioName::Sine1Hz => sine(1.0),
            ScenarioName::Sine5Hz => sine(5.0),
            ScenarioName::Sine => sine(c.sine_hz),
            ScenarioName::Chirp => Scenario::Chirp(Chirp {
                offset_nm: c.offset_nm,
                amplitude_nm: c.amplitude_nm,
                f0_hz: c.chirp_f0_hz,
                f1_hz: c.chirp_f1_hz,
                sweep_s: c.chirp_sweep_s,
                onset_s: c.onset_s,
            }),
            ScenarioName::Multisine => Scenario::Multisine(Multisine::new(
                c.offset_nm,
                c.amplitude_nm,
                c.multisine_f0_hz,
                c.multisine_f1_hz,
                c.multisine_tones,
                c.multisine_period_s,
                c.onset_s,
            )),
            ScenarioName::Steps => Scenario::Steps(Steps {
                levels_nm: c.levels_nm.clone(),
                hold_s: c.hold_s,
                prefilter_rad_s: c.prefilter_rad_s,
            }),
        }
    }

    /// Whether it ever finishes (steps and chirp do; sines and multisines run on).
    pub fn finishes(&self) -> bool {
        !matches!(self, Scenario::Sine(_) | Scenario::Multisine(_))
    }

    /// Natural length of the scenario, s.
    pub fn natural_duration_s(&self) -> f64 {
        match self {
            Scenario::Steps(s) => s.hold_s * s.levels_nm.len() as f64,
            Scenario::Sine(s) => s.onset_s + 0.5 + (5.0 / s.frequency_hz).max(2.0),
            Scenario::Chirp(c) => c.onset_s + c.sweep_s,
            Scenario::Multisine(m) => m.onset_s + 11.0 * m.period_s,
        }
    }

    /// Time from which tracking metrics are taken, s (after the fade-in transient).
    pub fn metrics_start_s(&self) -> f64 {
        match self {
            Scenario::Steps(_) => 0.0,
            Scenario::Sine(s) => s.onset_s + 0.5,
            Scenario::Chirp(c) => c.onset_s + 0.5,
            Scenario::Multisine(m) => m.onset_s + 0.5,
        }
    }

    /// Step instants and target levels (N m); empty for non-step scenarios.
    pub fn step_edges(&self) -> Vec<(f64, f64)> {
        match self {
            Scenario::Steps(s) => s.levels_nm.iter().enumerate().map(|(i, &l)| (i as f64 * s.hold_s, l)).collect(),
            _ => Vec::new(),
        }
    }

    /// `F_des(t)` and its derivatives.
    pub fn sample(&self, t: f64) -> ForceRef {
        match self {
            Scenario::Steps(s) => s.sample(t),
            Scenario::Sine(s) => {
                let w = 2.0 * PI * s.frequency_hz;
                let (sn, cs) = (w * t).sin_cos();
                faded(s.onset_s, t, s.offset_nm, s.amplitude_nm, (sn, cs * w, -sn * w * w))
            }
            Scenario::Chirp(c) => {
                let tc = t.min(c.sweep_s);
                let rate = (c.f1_hz - c.f0_hz) / c.sweep_s;
                let phase = 2.0 * PI * (c.f0_hz * tc + 0.5 * rate * tc * tc) + 2.0 * PI * c.f1_hz * (t - tc);
                let (dphase, ddphase) = if t < c.sweep_s {
                    (2.0 * PI * (c.f0_hz + rate * t), 2.0 * PI * rate)
                } else {
                    (2.0 * PI * c.f1_hz, 0.0)
                };
                let (sn, cs) = phase.sin_cos();
                let wave = (sn, cs * dphase, -sn * dphase * dphase + cs * ddphase);
                faded(c.onset_s, t, c.offset_nm, c.amplitude_nm, wave)
            }
            Scenario::Multisine(m) => {
                let (v, dv, ddv) = m.unit(t);
                faded(m.onset_s, t, m.offset_nm, m.amplitude_nm * m.scale, (v, dv, ddv))
            }
        }
    }
}

/// `window(t) * (offset + amplitude * wave(t))` with the product rule.
fn faded(onset_s: f64, t: f64, offset: f64, amplitude: f64, wave: (f64, f64, f64)) -> ForceRef {
    let (w, dw, ddw) = if onset_s > 0.0 {
        let (v, d, dd) = smoothstep5(t / onset_s);
        (v, d / onset_s, dd / (onset_s * onset_s))
    } else {
        (1.0, 0.0, 0.0)
    };
    let s = offset + amplitude * wave.0;
    let ds = amplitude * wave.1;
    let dds = amplitude * wave.2;
    ForceRef { f_nm: w * s, df_nm_s: dw * s + w * ds, ddf_nm_s2: ddw * s + 2.0 * dw * ds + w * dds }
}

impl Steps {
    fn sample(&self, t: f64) -> ForceRef {
        let mut out = ForceRef::default();
        let mut previous = 0.0;
        for (i, &level) in self.levels_nm.iter().enumerate() {
            let t0 = i as f64 * self.hold_s;
            if t < t0 {
                break;
            }
            let jump = level - previous;
            previous = level;
            if self.prefilter_rad_s <= 0.0 {
                out.f_nm = level;
                continue;
            }
            // Step response of w^3/(s+w)^3 and its derivatives.
            let w = self.prefilter_rad_s;
            let a = w * (t - t0);
            if a > 60.0 {
                out.f_nm += jump;
                continue;
            }
            let e = (-a).exp();
            out.f_nm += jump * (1.0 - e * (1.0 + a + 0.5 * a * a));
            out.df_nm_s += jump * w * 0.5 * a * a * e;
            out.ddf_nm_s2 += jump * w * w * (a - 0.5 * a * a) * e;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivatives(s: &Scenario, times: &[f64]) {
        let h = 1e-6;
        for &t in times {
            let r = s.sample(t);
            let (a, b) = (s.sample(t - h), s.sample(t + h));
            let scale = 1.0 + r.df_nm_s.abs();
            assert!(((b.f_nm - a.f_nm) / (2.0 * h) - r.df_nm_s).abs() < 1e-5 * scale, "d at {t}");
            let scale2 = 1.0 + r.ddf_nm_s2.abs();
            assert!(((b.df_nm_s - a.df_nm_s) / (2.0 * h) - r.ddf_nm_s2).abs() < 1e-4 * scale2, "dd at {t}");
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let c = crate::Config::default().scenario;
        for name in ScenarioName::ALL {
            let s = Scenario::from_config(&ScenarioConfig { name, ..c.clone() });
            check_derivatives(&s, &[0.1, 0.27, 0.61, 1.02, 2.5, 3.7]);
        }
    }

    #[test]
    fn the_multisine_peaks_at_its_amplitude_on_its_harmonics() {
        let c = ScenarioConfig { name: ScenarioName::Multisine, onset_s: 0.0, ..crate::Config::default().scenario };
        let Scenario::Multisine(m) = Scenario::from_config(&c) else { unreachable!() };
        let f: Vec<f64> = m.frequencies_hz().collect();
        assert!(f.len() > 20 && f.len() <= c.multisine_tones as usize, "{} tones", f.len());
        assert_eq!((f[0], *f.last().unwrap()), (c.multisine_f0_hz, c.multisine_f1_hz));
        assert!(f.windows(2).all(|w| w[1] > w[0]));
        let s = Scenario::Multisine(m.clone());
        let n = (c.multisine_period_s / 5e-4) as usize;
        let peak = (0..n).map(|i| (s.sample(i as f64 * 5e-4).f_nm - c.offset_nm).abs()).fold(0.0, f64::max);
        assert!(peak <= c.amplitude_nm * (1.0 + 1e-12) && peak > 0.97 * c.amplitude_nm, "peak {peak}");
        // periodic
        let (a, b) = (s.sample(0.123).f_nm, s.sample(0.123 + 3.0 * c.multisine_period_s).f_nm);
        assert!((a - b).abs() < 1e-12);
    }

    #[test]
    fn prefiltered_steps_reach_each_level() {
        let c = crate::Config::default().scenario;
        let s = Scenario::from_config(&c);
        for (i, &level) in c.levels_nm.iter().enumerate() {
            let t_end = (i as f64 + 1.0) * c.hold_s - 1e-3;
            assert!((s.sample(t_end).f_nm - level).abs() < 1e-9, "level {i}");
        }
    }

    #[test]
    fn raw_steps_have_zero_derivatives() {
        let c = ScenarioConfig { prefilter_rad_s: 0.0, ..crate::Config::default().scenario };
        let r = Scenario::from_config(&c).sample(2.5);
        assert_eq!(r, ForceRef { f_nm: c.levels_nm[2], df_nm_s: 0.0, ddf_nm_s2: 0.0 });
    }
}
