//! Allowed ranges that more than one part of the stack checks: the config
//! validation ([`crate::config`]), live parameter and setpoint requests
//! ([`crate::request`]), the disturbance observer and the dashboard. Each
//! range is defined here once; the callers word their own messages (which
//! name the key, the value and the range) around these numbers.
//!
//! Ranges that depend on the sample period `T` are functions of `period_s`.

/// Largest allowed `observer.max_gt` (the DOb bandwidth times the sample period), dimensionless.
pub const MAX_GT_CEILING: f64 = 10.0;

/// Largest DOb bandwidth allowed with `max_gt` (`observer.max_gt`) at sample
/// period `period_s`: `max_gt / T`, rad/s.
pub fn dob_bandwidth_max_rad_s(max_gt: f64, period_s: f64) -> f64 {
    max_gt / period_s
}

/// Whether DOb bandwidth `g_rad_s` is allowed under a maximum of `max_rad_s`:
/// finite, `> 0` and `<= max_rad_s` (rad/s).
pub fn dob_bandwidth_ok(g_rad_s: f64, max_rad_s: f64) -> bool {
    g_rad_s.is_finite() && g_rad_s > 0.0 && g_rad_s <= max_rad_s
}

/// Largest `|p| T` of a closed-loop pole `p`, and `w T` of a baseline loop's
/// bandwidth `w`, for sample period `T`; dimensionless.
pub const RATE_T_MAX: f64 = 1.0;

/// Fastest rate a loop sampled at `period_s` may be designed for: the largest
/// `|p|` of a closed-loop pole and the largest baseline-loop bandwidth,
/// `RATE_T_MAX / T`, rad/s.
pub fn rate_max_rad_s(period_s: f64) -> f64 {
    RATE_T_MAX / period_s
}

/// Whether closed-loop pole `p_rad_s` is allowed at sample period `period_s`:
/// finite, `< 0` (stable) and `>= -rate_max_rad_s(period_s)` (rad/s).
pub fn pole_ok(p_rad_s: f64, period_s: f64) -> bool {
    p_rad_s.is_finite() && p_rad_s < 0.0 && p_rad_s >= -rate_max_rad_s(period_s)
}

/// The Nyquist frequency of sample period `period_s`, `0.5 / T`, Hz: filter
/// cut-offs and chirp frequencies must stay below it.
pub fn nyquist_hz(period_s: f64) -> f64 {
    0.5 / period_s
}

/// Longest blend or fade of the force reference or the disturbance
/// compensation (`controller.resume_blend_s`, `controller.observer_loss_fade_s`,
/// a setpoint request's `blend_s`), s.
pub const BLEND_MAX_S: f64 = 10.0;

/// Whether blend or fade time `blend_s` is allowed: `>= 0` and `<= BLEND_MAX_S` (s).
pub fn blend_ok(blend_s: f64) -> bool {
    (0.0..=BLEND_MAX_S).contains(&blend_s)
}

/// The fewest estimates the `fit` extrapolation uses (`controller.fit_window_cycles`), cycles.
pub const FIT_WINDOW_MIN_CYCLES: u32 = 2;

/// The most estimates the `fit` extrapolation uses (`controller.fit_window_cycles`;
/// the size of the controller's fixed history), cycles.
pub const FIT_WINDOW_MAX_CYCLES: u32 = 64;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_period_dependent_ranges_at_2_khz() {
        let t = 0.0005;
        assert_eq!(dob_bandwidth_max_rad_s(1.0, t), 2000.0);
        assert!(dob_bandwidth_ok(2000.0, 2000.0) && !dob_bandwidth_ok(2000.1, 2000.0));
        assert!(!dob_bandwidth_ok(0.0, 2000.0) && !dob_bandwidth_ok(f64::NAN, 2000.0));
        assert_eq!(rate_max_rad_s(t), 2000.0);
        assert!(pole_ok(-2000.0, t) && !pole_ok(-2001.0, t) && !pole_ok(0.0, t) && !pole_ok(f64::NEG_INFINITY, t));
        assert_eq!(nyquist_hz(t), 1000.0);
        assert!(blend_ok(0.0) && blend_ok(BLEND_MAX_S) && !blend_ok(-1.0) && !blend_ok(f64::NAN));
    }
}
