//! Input logic of the dashboard that tunes the DOb bandwidth: stepping in
//! logarithmic steps and validating a typed value before anything is sent.
//! Pure functions; the terminal front end builds on them.

use thiserror::Error;

/// Bandwidth steps per decade for the up/down keys (8: ×1.33 per press).
pub const STEPS_PER_DECADE: f64 = 8.0;
/// Lowest bandwidth the keys step down to, rad/s.
pub const MIN_STEP_BANDWIDTH_RAD_S: f64 = 1.0;

/// A typed bandwidth the dashboard refuses (nothing is sent).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum InputError {
    /// Not a number at all.
    #[error("`{0}` is not a number")]
    NotANumber(String),
    /// A number outside (0, max].
    #[error("{value} rad/s is out of range: must be > 0 and <= {max} rad/s")]
    OutOfRange {
        /// The typed value.
        value: f64,
        /// The largest allowed bandwidth, rad/s.
        max: f64,
    },
}

/// `g` moved by `steps` logarithmic steps, kept within [1 rad/s, `max`].
pub fn step_bandwidth(g: f64, steps: i32, max_rad_s: f64) -> f64 {
    let g = if g.is_finite() && g > 0.0 { g } else { MIN_STEP_BANDWIDTH_RAD_S };
    (g * 10f64.powf(steps as f64 / STEPS_PER_DECADE)).clamp(MIN_STEP_BANDWIDTH_RAD_S, max_rad_s)
}

/// Parse a typed bandwidth (rad/s); accepted only if finite, > 0 and <= `max_rad_s`.
pub fn parse_bandwidth(text: &str, max_rad_s: f64) -> Result<f64, InputError> {
    let t = text.trim();
    let value: f64 = t.parse().map_err(|_| InputError::NotANumber(t.to_string()))?;
    if sea_core::limits::dob_bandwidth_ok(value, max_rad_s) {
        Ok(value)
    } else {
        Err(InputError::OutOfRange { value, max: max_rad_s })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_values_are_validated() {
        assert_eq!(parse_bandwidth(" 250 ", 2000.0), Ok(250.0));
        for bad in ["0", "-5", "1e9", "inf", "NaN"] {
            assert!(matches!(parse_bandwidth(bad, 2000.0), Err(InputError::OutOfRange { .. })), "{bad}");
        }
        assert!(matches!(parse_bandwidth("fast", 2000.0), Err(InputError::NotANumber(_))));
        assert!(matches!(parse_bandwidth("", 2000.0), Err(InputError::NotANumber(_))));
    }

    #[test]
    fn eight_steps_make_a_decade_and_the_range_holds() {
        let g = step_bandwidth(100.0, 8, 2000.0);
        assert!((g - 1000.0).abs() < 1e-9);
        assert_eq!(step_bandwidth(1500.0, 3, 2000.0), 2000.0);
        assert_eq!(step_bandwidth(1.2, -5, 2000.0), 1.0);
        assert_eq!(step_bandwidth(f64::NAN, 0, 2000.0), 1.0);
    }

    proptest::proptest! {
        #[test]
        fn up_then_down_returns(g in 1.0_f64..100.0, n in 0_i32..8) {
            let back = step_bandwidth(step_bandwidth(g, n, 2000.0), -n, 2000.0);
            proptest::prop_assert!((back - g).abs() < 1e-9 * g);
        }
    }
}
