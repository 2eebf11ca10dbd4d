//! `[scenario]`: which force reference runs, and its steps, sines and chirp.

use serde::{Deserialize, Serialize};

use super::checks::{below_nyquist, check, finite, non_negative, ordered, positive};
use crate::ConfigError;

/// Name of a force-reference scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ScenarioName {
    /// The regulation step sequence.
    #[serde(rename = "steps")]
    Steps,
    /// 7 + 3 sin(2 pi t) mN m.
    #[serde(rename = "sine-1hz")]
    Sine1Hz,
    /// 7 + 3 sin(10 pi t) mN m.
    #[serde(rename = "sine-5hz")]
    Sine5Hz,
    /// Linear chirp around the offset.
    #[serde(rename = "chirp")]
    Chirp,
    /// offset + amplitude sin(2 pi `sine_hz` t): any frequency (`sea bode` steps it).
    #[serde(rename = "sine")]
    Sine,
    /// A periodic multisine of `multisine_tones` tones from `multisine_f0_hz`
    /// to `multisine_f1_hz` on the harmonics of `1 / multisine_period_s`
    /// (Schroeder phases), peak `amplitude_nm` about `offset_nm`: the
    /// excitation of `sea identify`.
    #[serde(rename = "multisine")]
    Multisine,
}

impl ScenarioName {
    /// Every scenario.
    pub const ALL: [ScenarioName; 6] =
        [Self::Steps, Self::Sine1Hz, Self::Sine5Hz, Self::Chirp, Self::Sine, Self::Multisine];

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Steps => "steps",
            Self::Sine1Hz => "sine-1hz",
            Self::Sine5Hz => "sine-5hz",
            Self::Chirp => "chirp",
            Self::Sine => "sine",
            Self::Multisine => "multisine",
        }
    }
}

/// Force-reference scenario settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Which scenario.
    pub name: ScenarioName,
    /// Run length, s (0 = the scenario's natural length).
    pub duration_s: f64,
    /// Step levels, N m.
    pub levels_nm: Vec<f64>,
    /// Hold per step level, s.
    pub hold_s: f64,
    /// Step prefilter bandwidth, rad/s (0 = raw steps).
    pub prefilter_rad_s: f64,
    /// Offset of sines and chirp, N m.
    pub offset_nm: f64,
    /// Amplitude of sines and chirp, N m.
    pub amplitude_nm: f64,
    /// Fade-in of sines and chirp, s.
    pub onset_s: f64,
    /// Chirp start frequency, Hz.
    pub chirp_f0_hz: f64,
    /// Chirp end frequency, Hz.
    pub chirp_f1_hz: f64,
    /// Chirp sweep time, s.
    pub chirp_sweep_s: f64,
    /// Frequency of the `sine` scenario, Hz.
    pub sine_hz: f64,
    /// Lowest tone of the multisine, Hz (rounded up to a harmonic of `1 / multisine_period_s`).
    pub multisine_f0_hz: f64,
    /// Highest tone of the multisine, Hz (below Nyquist).
    pub multisine_f1_hz: f64,
    /// Tones of the multisine, log-spaced over the harmonics between f0 and f1 (fewer where they are dense).
    pub multisine_tones: u32,
    /// Period of the multisine, s: a whole number of samples; its tones are harmonics of `1 / period`.
    pub multisine_period_s: f64,
    /// Restart the scenario (blended) when it finishes, so a live stack never
    /// goes flat; sines never finish. The dashboard toggles it.
    pub repeat: bool,
}

impl ScenarioConfig {
    /// Check the `scenario.*` keys at sample period `period_s`, s: the length
    /// at most a day, at least one finite level, the chirp ordered and below Nyquist,
    /// the sine's frequency below Nyquist.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        let d = self.duration_s;
        check("scenario.duration_s", d, (0.0..=86_400.0).contains(&d), ">= 0 and <= 86400 s (0 = natural length)")?;
        check("scenario.levels_nm", self.levels_nm.len() as f64, !self.levels_nm.is_empty(), "a non-empty list")?;
        for (i, &l) in self.levels_nm.iter().enumerate() {
            finite(&format!("scenario.levels_nm[{i}]"), l)?;
        }
        positive("scenario.hold_s", self.hold_s)?;
        non_negative("scenario.prefilter_rad_s", self.prefilter_rad_s)?;
        finite("scenario.offset_nm", self.offset_nm)?;
        finite("scenario.amplitude_nm", self.amplitude_nm)?;
        non_negative("scenario.onset_s", self.onset_s)?;
        positive("scenario.chirp_f0_hz", self.chirp_f0_hz)?;
        below_nyquist("scenario.chirp_f1_hz", self.chirp_f1_hz, period_s)?;
        ordered("scenario.chirp_f0_hz", self.chirp_f0_hz, "scenario.chirp_f1_hz", self.chirp_f1_hz, false)?;
        positive("scenario.chirp_sweep_s", self.chirp_sweep_s)?;
        positive("scenario.sine_hz", self.sine_hz)?;
        below_nyquist("scenario.sine_hz", self.sine_hz, period_s)?;
        self.validate_multisine(period_s)
    }

    /// The multisine's keys: a period of a whole number of samples (at most
    /// 60 s), the tones ordered, below Nyquist and at least one harmonic of
    /// the period apart at f0.
    fn validate_multisine(&self, period_s: f64) -> Result<(), ConfigError> {
        let p = self.multisine_period_s;
        let samples = p / period_s;
        check(
            "scenario.multisine_period_s",
            p,
            p > 0.0 && p <= 60.0 && (samples - samples.round()).abs() < 1e-6 && samples.round() >= 4.0,
            &format!("> 0 and <= 60 s, a whole number (>= 4) of sample periods ({period_s} s)"),
        )?;
        check(
            "scenario.multisine_f0_hz",
            self.multisine_f0_hz,
            self.multisine_f0_hz >= 1.0 / p,
            &format!(">= 1 / multisine_period_s = {} Hz", 1.0 / p),
        )?;
        below_nyquist("scenario.multisine_f1_hz", self.multisine_f1_hz, period_s)?;
        ordered(
            "scenario.multisine_f0_hz",
            self.multisine_f0_hz,
            "scenario.multisine_f1_hz",
            self.multisine_f1_hz,
            false,
        )?;
        let t = f64::from(self.multisine_tones);
        check("scenario.multisine_tones", t, (1.0..=1000.0).contains(&t), "1..=1000")
    }
}
