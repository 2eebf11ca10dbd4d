//! Input of the dashboard that tunes the DOb bandwidth: key presses become
//! [`Action`]s ([`App::on_key`]), the bandwidth steps logarithmically, and a
//! typed value is validated before anything is sent. Pure; the terminal
//! front end ([`crate::run`]) builds on it.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use sea_core::config::{ControllerKind, ScenarioName};
use sea_core::msg::{
    OperatorAction, ParamsMsg, SetpointMsg, REPEAT_OFF, REPEAT_ON, SETPOINT_KEEP, SETPOINT_RELEASE, SETPOINT_TAKE_BACK,
};
use sea_core::poles::{check_poles_range, parse_poles};
use thiserror::Error;

use crate::app::{Action, App, Typing};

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

impl App {
    /// Handle one key press; a request goes to [`App::target`].
    pub fn on_key(&mut self, key: KeyEvent) -> Action {
        let target = self.target();
        match self.key_action(key) {
            Action::Params(p) => Action::Params(ParamsMsg { axis: target, ..p }),
            Action::Setpoint(s) => Action::Setpoint(SetpointMsg { axis: target, ..s }),
            a => a,
        }
    }

    fn key_action(&mut self, key: KeyEvent) -> Action {
        if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
            return Action::StopStack;
        }
        if let Some(typing) = self.typing.take() {
            return self.on_typing_key(typing, key);
        }
        if self.help {
            self.help = false;
            return Action::None;
        }
        let with = |p: ParamsMsg| Action::Params(ParamsMsg { request_id: 0, t_ns: 0, ..p });
        match key.code {
            KeyCode::Char('q') | KeyCode::Esc => Action::Quit,
            KeyCode::Char('?') | KeyCode::F(1) => {
                self.help = true;
                Action::None
            }
            KeyCode::Up | KeyCode::Char('+') | KeyCode::Char('k') => self.step(1),
            KeyCode::Down | KeyCode::Char('-') | KeyCode::Char('j') => self.step(-1),
            KeyCode::Char('g') => {
                self.typing = Some(Typing::Bandwidth(String::new()));
                Action::None
            }
            KeyCode::Char('p') => {
                self.typing = Some(Typing::Poles(String::new()));
                Action::None
            }
            KeyCode::Char('c') => {
                let next = (self.params().controller + 1) % ControllerKind::FORCE.len() as u32;
                with(ParamsMsg { controller: next, ..*self.params() })
            }
            KeyCode::Char('s') => {
                self.scenario = (self.scenario + 1) % ScenarioName::ALL.len();
                Action::Setpoint(SetpointMsg { scenario: self.scenario as u32, blend_s: 0.5, ..Default::default() })
            }
            KeyCode::Char('l') => {
                self.repeat = !self.repeat;
                let repeat = if self.repeat { REPEAT_ON } else { REPEAT_OFF };
                Action::Setpoint(SetpointMsg { scenario: SETPOINT_KEEP, repeat, ..Default::default() })
            }
            KeyCode::Char('b') => {
                // Take the axis back from its application, or give it back.
                let held = self.shown().stream.is_some_and(|m| m.operator == 1);
                let scenario = if held { SETPOINT_RELEASE } else { SETPOINT_TAKE_BACK };
                Action::Setpoint(SetpointMsg { scenario, blend_s: 0.5, ..Default::default() })
            }
            KeyCode::Char('e') | KeyCode::Char(' ') => Action::Operator(OperatorAction::EStop),
            KeyCode::Char('r') => Action::Operator(OperatorAction::Reset),
            KeyCode::Tab => {
                self.select((self.selected() + 1) % self.axes.len());
                Action::None
            }
            KeyCode::BackTab => {
                self.select((self.selected() + self.axes.len() - 1) % self.axes.len());
                Action::None
            }
            KeyCode::Char('a') if self.axes.len() > 1 => {
                self.all_axes = !self.all_axes;
                Action::None
            }
            _ => Action::None,
        }
    }

    fn step(&mut self, steps: i32) -> Action {
        let g = step_bandwidth(self.params().dob_bandwidth_rad_s, steps, self.max_bandwidth_rad_s);
        Action::Params(ParamsMsg { request_id: 0, t_ns: 0, dob_bandwidth_rad_s: g, ..*self.params() })
    }

    fn on_typing_key(&mut self, typing: Typing, key: KeyEvent) -> Action {
        let (mut text, is_bandwidth) = match typing {
            Typing::Bandwidth(t) => (t, true),
            Typing::Poles(t) => (t, false),
        };
        let keep = |text: String| if is_bandwidth { Typing::Bandwidth(text) } else { Typing::Poles(text) };
        match key.code {
            KeyCode::Esc => Action::None,
            KeyCode::Enter => match self.parse_typed(&text, is_bandwidth) {
                Ok(p) => Action::Params(p),
                Err(why) => {
                    self.event(format!("refused (nothing sent): {why}"));
                    self.outcome = Some(Err(format!("refused: {why}")));
                    Action::None
                }
            },
            KeyCode::Backspace => {
                text.pop();
                self.typing = Some(keep(text));
                Action::None
            }
            KeyCode::Char(ch) if text.len() < 64 => {
                text.push(ch);
                self.typing = Some(keep(text));
                Action::None
            }
            _ => {
                self.typing = Some(keep(text));
                Action::None
            }
        }
    }

    /// A typed value as a request, or why it is refused (then nothing is sent).
    fn parse_typed(&self, text: &str, is_bandwidth: bool) -> Result<ParamsMsg, String> {
        if is_bandwidth {
            let g = parse_bandwidth(text, self.max_bandwidth_rad_s).map_err(|e| e.to_string())?;
            return Ok(ParamsMsg { request_id: 0, t_ns: 0, dob_bandwidth_rad_s: g, ..*self.params() });
        }
        let poles = parse_poles(text).map_err(|e| e.to_string())?;
        check_poles_range(&poles, self.period_s).map_err(|e| e.to_string())?;
        Ok(ParamsMsg { request_id: 0, t_ns: 0, poles_rad_s: poles, ..*self.params() })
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

#[cfg(test)]
mod key_tests {
    use super::*;
    use crate::app::controller_name;
    use sea_core::msg::{AckMsg, Role};
    use sea_core::Config;

    fn key(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    fn app() -> App {
        App::new("t", &Config::default())
    }

    fn type_text(a: &mut App, start: char, text: &str) -> Action {
        assert_eq!(a.on_key(key(KeyCode::Char(start))), Action::None);
        for ch in text.chars() {
            assert_eq!(a.on_key(key(KeyCode::Char(ch))), Action::None);
        }
        a.on_key(key(KeyCode::Enter))
    }

    #[test]
    fn b_takes_the_axis_back_from_its_application_and_then_gives_it_back() {
        let mut a = app();
        let Action::Setpoint(s) = a.on_key(key(KeyCode::Char('b'))) else { panic!("setpoint") };
        assert_eq!(s.scenario, SETPOINT_TAKE_BACK);
        a.on_stream(&sea_core::msg::StreamMsg { operator: 1, ..Default::default() });
        assert_eq!(crate::ui::source_line(a.shown().stream.as_ref()), "source: operator (taken back; b gives it back)");
        let Action::Setpoint(s) = a.on_key(key(KeyCode::Char('b'))) else { panic!("setpoint") };
        assert_eq!(s.scenario, SETPOINT_RELEASE);
    }

    #[test]
    fn keys_map_to_actions() {
        let mut a = app();
        assert_eq!(a.on_key(key(KeyCode::Char('q'))), Action::Quit);
        assert_eq!(a.on_key(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)), Action::StopStack);
        assert_eq!(a.on_key(key(KeyCode::Char('e'))), Action::Operator(OperatorAction::EStop));
        assert_eq!(a.on_key(key(KeyCode::Char('r'))), Action::Operator(OperatorAction::Reset));
        let Action::Params(up) = a.on_key(key(KeyCode::Up)) else { panic!("params") };
        assert!((up.dob_bandwidth_rad_s - step_bandwidth(500.0, 1, 2000.0)).abs() < 1e-9);
        assert_eq!(up.poles_rad_s, Config::default().controller.poles_rad_s, "the rest of the set unchanged");
        let Action::Params(down) = a.on_key(key(KeyCode::Char('-'))) else { panic!("params") };
        assert!(down.dob_bandwidth_rad_s < 500.0);
        let Action::Params(c) = a.on_key(key(KeyCode::Char('c'))) else { panic!("params") };
        assert_eq!(controller_name(c.controller), "pid");
        let Action::Setpoint(s) = a.on_key(key(KeyCode::Char('s'))) else { panic!("setpoint") };
        assert_eq!(ScenarioName::ALL[s.scenario as usize], ScenarioName::Sine1Hz);
        // `l` toggles the repeat (on by default) without touching the reference.
        let Action::Setpoint(s) = a.on_key(key(KeyCode::Char('l'))) else { panic!("setpoint") };
        assert_eq!((s.scenario, s.repeat, a.repeat), (SETPOINT_KEEP, REPEAT_OFF, false));
        let Action::Setpoint(s) = a.on_key(key(KeyCode::Char('l'))) else { panic!("setpoint") };
        assert_eq!((s.repeat, a.repeat), (REPEAT_ON, true));
        assert_eq!(a.on_key(key(KeyCode::Char('?'))), Action::None);
        assert!(a.help);
        assert_eq!(a.on_key(key(KeyCode::Char('x'))), Action::None, "any key closes the help");
        assert!(!a.help);
    }

    #[test]
    fn a_typed_bandwidth_is_sent_and_out_of_range_ones_are_refused_on_screen() {
        let mut a = app();
        let Action::Params(p) = type_text(&mut a, 'g', "800") else { panic!("sent") };
        assert_eq!(p.dob_bandwidth_rad_s, 800.0);
        for bad in ["0", "-5", "1e9", "fast", ""] {
            assert_eq!(type_text(&mut a, 'g', bad), Action::None, "{bad}: nothing sent");
            assert!(matches!(&a.outcome, Some(Err(m)) if m.starts_with("refused")), "{bad}: {:?}", a.outcome);
        }
        // Esc leaves typing without sending.
        a.on_key(key(KeyCode::Char('g')));
        a.on_key(key(KeyCode::Char('9')));
        assert_eq!(a.on_key(key(KeyCode::Esc)), Action::None);
        assert!(a.typing.is_none());
    }

    #[test]
    fn typed_poles_are_checked() {
        let mut a = app();
        let Action::Params(p) = type_text(&mut a, 'p', "-80, -80, -120, -120") else { panic!("sent") };
        assert_eq!(p.poles_rad_s, [-80.0, -80.0, -120.0, -120.0]);
        for bad in ["-80,-80,-120", "-80,-80,-120,5", "a,b,c,d", "-80,-80,-120,-3000"] {
            assert_eq!(type_text(&mut a, 'p', bad), Action::None, "{bad}");
        }
    }

    #[test]
    fn a_request_is_pending_until_both_answer_then_applied_or_refused() {
        let mut a = app();
        let action = a.on_key(key(KeyCode::Up));
        a.sent(7, &action);
        assert!(a.pending.is_some());
        let Action::Params(p) = action else { panic!() };
        let obs = AckMsg {
            request_id: 7,
            seq: 1200,
            role: Role::Observer as u32,
            accepted: 1,
            dob_bandwidth_rad_s: p.dob_bandwidth_rad_s,
            ..Default::default()
        };
        a.on_ack(&obs);
        assert!(a.pending.is_some(), "still waiting for the controller");
        a.on_ack(&AckMsg { role: Role::Controller as u32, poles_rad_s: p.poles_rad_s, ..obs });
        assert!(a.pending.is_none());
        assert!(matches!(&a.outcome, Some(Ok(m)) if m.ends_with("applied at cycle 1200")), "{:?}", a.outcome);
        assert_eq!(a.params().dob_bandwidth_rad_s, p.dob_bandwidth_rad_s);
        // A refused one keeps the values and shows the reason.
        let action = a.on_key(key(KeyCode::Up));
        a.sent(8, &action);
        let why = sea_core::msg::Text::new("dob_bandwidth_rad_s = 9 refused: must be ...");
        for role in [Role::Observer, Role::Controller] {
            a.on_ack(&AckMsg { request_id: 8, role: role as u32, accepted: 0, text: why, ..Default::default() });
        }
        assert!(matches!(&a.outcome, Some(Err(m)) if m.contains("refused")));
        assert_eq!(a.params().dob_bandwidth_rad_s, p.dob_bandwidth_rad_s);
    }
}
