//! `[timing]`: the control sample period every period-dependent range derives from.

use serde::{Deserialize, Serialize};

use super::checks::check;
use crate::ConfigError;

/// Sampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// Control sample period T, s.
    pub sample_period_s: f64,
}

/// A duration in whole nanoseconds (rounded), ns: every conversion of a
/// period or a budget from seconds goes through here, so none truncates.
pub fn whole_ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

impl TimingConfig {
    /// The sample period in whole nanoseconds (rounded), ns.
    pub fn period_ns(&self) -> u64 {
        whole_ns(self.sample_period_s)
    }

    /// Check `timing.sample_period_s`: > 0 and <= 0.1 s.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = self.sample_period_s;
        check("timing.sample_period_s", t, t > 0.0 && t <= 0.1, "> 0 and <= 0.1 s")
    }
}
