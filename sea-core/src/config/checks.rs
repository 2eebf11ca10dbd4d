//! The small checks the section validators are written with. Each names the
//! key, the value and the allowed range in its error.

use crate::limits;
use crate::ConfigError;

/// `value` is finite and `ok`; else out of range, allowed `allowed`.
pub(super) fn check(key: &str, value: f64, ok: bool, allowed: &str) -> Result<(), ConfigError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange { key: key.into(), value: value.to_string(), allowed: allowed.into() })
    }
}

/// `v` is finite.
pub(super) fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    check(key, v, true, "finite")
}

/// `v` is finite and > 0.
pub(super) fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    check(key, v, v > 0.0, "finite and > 0")
}

/// `v` is finite and >= 0.
pub(super) fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    check(key, v, v >= 0.0, "finite and >= 0")
}

/// Frequency `v` (Hz) is >= 0 and below the Nyquist frequency of `period_s`.
pub(super) fn below_nyquist(key: &str, v: f64, period_s: f64) -> Result<(), ConfigError> {
    let nyquist = limits::nyquist_hz(period_s);
    check(key, v, v >= 0.0 && v < nyquist, &format!(">= 0 and < {nyquist} Hz (Nyquist)"))
}

/// `lv < hv` (or equal, if `allow_equal`).
pub(super) fn ordered(low: &str, lv: f64, high: &str, hv: f64, allow_equal: bool) -> Result<(), ConfigError> {
    if lv < hv || (allow_equal && lv == hv) {
        Ok(())
    } else {
        Err(ConfigError::Order { low: low.into(), low_value: lv, high: high.into(), high_value: hv })
    }
}

/// Both finite, and `low < high`.
pub(super) fn finite_ordered(low: &str, lv: f64, high: &str, hv: f64) -> Result<(), ConfigError> {
    finite(low, lv)?;
    finite(high, hv)?;
    ordered(low, lv, high, hv, false)
}
