//! Validation of run-time requests (parameters, setpoints) and the
//! acknowledgement the receiving process publishes. A request is checked
//! whole, by every process that receives it, before any part of it is
//! applied: a refused request changes nothing anywhere.

use thiserror::Error;

use crate::config::{Config, ControllerKind, ScenarioName};
use crate::limits::{self, BLEND_MAX_S, RATE_T_MAX};
use crate::msg::{
    AckMsg, ParamsMsg, Role, SetpointMsg, Text, REPEAT_OFF, REPEAT_ON, REPEAT_UNCHANGED, SETPOINT_CONSTANT,
    SETPOINT_KEEP, SETPOINT_RELEASE, SETPOINT_TAKE_BACK,
};

/// Why a request was refused (the previous values stay).
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{field} = {value} refused: must be {allowed}")]
pub struct RequestError {
    /// The request field.
    pub field: String,
    /// The value asked for.
    pub value: String,
    /// The allowed range.
    pub allowed: String,
}

fn refuse(field: &str, value: f64, ok: bool, allowed: String) -> Result<(), RequestError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(RequestError { field: field.into(), value: value.to_string(), allowed })
    }
}

/// Check a parameter request against what the discrete observer and the
/// controller tolerate at the configured sample period.
pub fn validate_params(config: &Config, p: &ParamsMsg) -> Result<(), RequestError> {
    let t = config.timing.sample_period_s;
    let gmax = config.observer.max_bandwidth_rad_s(t);
    let g = p.dob_bandwidth_rad_s;
    refuse(
        "dob_bandwidth_rad_s",
        g,
        limits::dob_bandwidth_ok(g, gmax),
        format!("> 0 and <= {gmax} rad/s (observer.max_gt / T)"),
    )?;
    let pmax = limits::rate_max_rad_s(t);
    for (i, &pole) in p.poles_rad_s.iter().enumerate() {
        refuse(
            &format!("poles_rad_s[{i}]"),
            pole,
            limits::pole_ok(pole, t),
            format!("< 0 (stable) and >= -{pmax} rad/s (|p| T <= {RATE_T_MAX})"),
        )?;
    }
    // A request switches among the force controllers; `excite` (identification) only starts from a config.
    let n = ControllerKind::FORCE.len();
    let current = ControllerKind::ALL.iter().position(|k| *k == config.controller.kind);
    if p.controller as usize >= n && current != Some(p.controller as usize) {
        return Err(RequestError {
            field: "controller".into(),
            value: p.controller.to_string(),
            allowed: format!(
                "0..{n} ({})",
                ControllerKind::FORCE.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
            ),
        });
    }
    Ok(())
}

impl ParamsMsg {
    /// The request that changes nothing: the values of `config`.
    pub fn from_config(config: &Config) -> Self {
        let kind = ControllerKind::ALL.iter().position(|k| *k == config.controller.kind).unwrap_or(0);
        Self {
            dob_bandwidth_rad_s: config.observer.bandwidth_rad_s,
            poles_rad_s: config.controller.poles_rad_s,
            controller: kind as u32,
            ..Default::default()
        }
    }
}

/// Check a setpoint request.
pub fn validate_setpoint(config: &Config, s: &SetpointMsg) -> Result<(), RequestError> {
    let n = ScenarioName::ALL.len();
    let special = [SETPOINT_CONSTANT, SETPOINT_KEEP, SETPOINT_TAKE_BACK, SETPOINT_RELEASE];
    if !special.contains(&s.scenario) && s.scenario as usize >= n {
        return Err(RequestError {
            field: "scenario".into(),
            value: s.scenario.to_string(),
            allowed: format!(
                "0..{n} (a scenario), {SETPOINT_CONSTANT} (a constant force), {SETPOINT_KEEP} (keep the reference), \
                 {SETPOINT_TAKE_BACK} (take the axis back from its application) or {SETPOINT_RELEASE} (release it)"
            ),
        });
    }
    if s.repeat > REPEAT_OFF {
        return Err(RequestError {
            field: "repeat".into(),
            value: s.repeat.to_string(),
            allowed: format!("{REPEAT_UNCHANGED} (unchanged), {REPEAT_ON} (on) or {REPEAT_OFF} (off)"),
        });
    }
    let fmax = config.supervisor.torque_max_nm;
    refuse("f_nm", s.f_nm, s.f_nm.abs() <= fmax, format!("within ±{fmax} N m (supervisor.torque_max_nm)"))?;
    refuse("blend_s", s.blend_s, limits::blend_ok(s.blend_s), format!(">= 0 and <= {BLEND_MAX_S} s"))
}

impl AckMsg {
    /// The answer of `role` to request `request_id`, taking effect in cycle `seq`.
    pub fn answer(role: Role, request_id: u64, seq: u64, t_ns: u64, result: Result<(), String>) -> Self {
        let (accepted, text) = match result {
            Ok(()) => (1, Text::default()),
            Err(e) => (0, Text::new(&e)),
        };
        Self { request_id, t_ns, seq, role: role as u32, accepted, text, ..Default::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(g: f64, poles: [f64; 4]) -> ParamsMsg {
        ParamsMsg { request_id: 1, dob_bandwidth_rad_s: g, poles_rad_s: poles, ..Default::default() }
    }

    #[test]
    fn parameter_requests_are_checked_whole() {
        let c = Config::default();
        let ok = [-75.0, -75.0, -100.0, -100.0];
        assert!(validate_params(&c, &params(800.0, ok)).is_ok());
        for (g, poles, field) in [
            (0.0, ok, "dob_bandwidth_rad_s"),
            (-5.0, ok, "dob_bandwidth_rad_s"),
            (f64::NAN, ok, "dob_bandwidth_rad_s"),
            (2000.1, ok, "dob_bandwidth_rad_s"),
            (1e9, ok, "dob_bandwidth_rad_s"),
            (500.0, [-75.0, 3.0, -100.0, -100.0], "poles_rad_s[1]"),
            (500.0, [-75.0, -75.0, 0.0, -100.0], "poles_rad_s[2]"),
            (500.0, [-75.0, -75.0, -100.0, -2001.0], "poles_rad_s[3]"),
        ] {
            let e = validate_params(&c, &params(g, poles)).expect_err(field);
            assert_eq!(e.field, field);
            assert!(e.to_string().contains("refused: must be"), "{e}");
        }
    }

    #[test]
    fn an_unknown_controller_is_refused() {
        let c = Config::default();
        let p = ParamsMsg { controller: 5, ..ParamsMsg::from_config(&c) };
        assert_eq!(validate_params(&c, &p).unwrap_err().field, "controller");
        assert!(validate_params(&c, &ParamsMsg { controller: 3, ..p }).is_ok());
        // The excitation is not a live switch, but a stack running it may keep it.
        assert_eq!(validate_params(&c, &ParamsMsg { controller: 4, ..p }).unwrap_err().field, "controller");
        let excite = Config::load(None, &["controller.kind=\"excite\"".into()]).unwrap();
        assert!(validate_params(&excite, &ParamsMsg::from_config(&excite)).is_ok());
    }

    #[test]
    fn setpoint_requests_are_checked() {
        let c = Config::default();
        let s = SetpointMsg { request_id: 1, scenario: 1, blend_s: 0.5, ..Default::default() };
        assert!(validate_setpoint(&c, &s).is_ok());
        assert!(validate_setpoint(&c, &SetpointMsg { scenario: SETPOINT_CONSTANT, f_nm: 0.005, ..s }).is_ok());
        assert_eq!(validate_setpoint(&c, &SetpointMsg { scenario: 7, ..s }).unwrap_err().field, "scenario");
        assert_eq!(validate_setpoint(&c, &SetpointMsg { f_nm: 0.5, ..s }).unwrap_err().field, "f_nm");
        assert_eq!(validate_setpoint(&c, &SetpointMsg { blend_s: -1.0, ..s }).unwrap_err().field, "blend_s");
        assert!(validate_setpoint(&c, &SetpointMsg { scenario: SETPOINT_KEEP, repeat: REPEAT_OFF, ..s }).is_ok());
        assert_eq!(validate_setpoint(&c, &SetpointMsg { repeat: 3, ..s }).unwrap_err().field, "repeat");
    }
}
