//! Safety rules of the SEA stack as pure code: no clock, no I/O. Every cycle
//! the measured state, the torque command and the disturbance estimate are
//! checked against the limits of `[supervisor]`, and every process's
//! messages for staleness (in cycles); the first violation trips a latch
//! that only an operator reset clears, and only once every condition is
//! clear again. [`stage::SupervisorStage`] is the per-cycle logic the
//! supervisor process and the in-process harness share.

pub mod process;
pub mod stage;

use sea_core::config::SupervisorConfig;
use sea_core::model::{all_finite, DisturbanceTorques};
use sea_core::msg::Role;
use sea_core::State;

/// The name of a robot's axis for the whole process's life, as
/// [`Trip::OtherAxis`] names it (trips are plain `Copy` values): each
/// distinct name is stored once.
pub fn axis_label(name: &str) -> &'static str {
    static NAMES: std::sync::Mutex<Vec<&'static str>> = std::sync::Mutex::new(Vec::new());
    let mut names = NAMES.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(n) = names.iter().find(|n| **n == name) {
        return n;
    }
    let n: &'static str = Box::leak(name.to_owned().into_boxed_str());
    names.push(n);
    n
}

/// Why the supervisor tripped (values in SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trip {
    /// A value was NaN or infinite.
    NonFinite(&'static str),
    /// |torque command| above the limit, N m.
    Torque {
        /// Commanded torque, N m.
        value: f64,
        /// Limit, N m.
        limit: f64,
    },
    /// |q1 - q2| above the limit, rad.
    Deflection {
        /// Measured deflection, rad.
        value: f64,
        /// Limit, rad.
        limit: f64,
    },
    /// |q2'| above the limit, rad/s.
    LinkSpeed {
        /// Measured link speed, rad/s.
        value: f64,
        /// Limit, rad/s.
        limit: f64,
    },
    /// q2 outside [min, max], rad.
    LinkPosition {
        /// Measured link angle, rad.
        value: f64,
        /// Lower limit, rad.
        min: f64,
        /// Upper limit, rad.
        max: f64,
    },
    /// |d1^| or |d2^| above the plausible bound, N m.
    Disturbance {
        /// The estimate, N m.
        value: f64,
        /// Bound, N m.
        limit: f64,
    },
    /// A process published nothing new for `cycles` cycles, beyond its budget.
    Stale {
        /// The silent process.
        role: Role,
        /// Cycles since its last message.
        cycles: u64,
        /// How late it reported waking once it came back, µs (0: not back, or
        /// no report: a hang or a death).
        woke_late_us: u64,
    },
    /// drive-io missed this many deadlines in a row.
    MissStreak {
        /// Consecutive misses.
        count: u32,
        /// The longest stall measured over the streak, µs: how late drive-io
        /// woke for a cycle, or how late the controller reported waking (0: none).
        woke_late_us: u64,
        /// How late drive-io woke over all the streak's cycles together, and
        /// the controller reported waking meanwhile, µs: a throttled host
        /// makes them late a little every cycle, with no one stall as long
        /// as the budget.
        late_total_us: u64,
    },
    /// The operator pressed e-stop.
    EStop,
    /// The controller refused its input (it commanded zero torque).
    ControllerFault,
    /// The drive reports a fault (CiA 402 Fault) with this error code (0x603F).
    DriveFault {
        /// The drive's error code.
        code: u16,
    },
    /// The supervisor (re)started while the loop was already running: the
    /// cycles before it were unsupervised, so torque waits for an operator reset.
    StartedMidRun {
        /// The first cycle it saw.
        seq: u64,
    },
    /// Another axis of the robot tripped and `supervisor.trip_scope = "all"`.
    OtherAxis {
        /// The axis that tripped.
        axis: &'static str,
    },
}

impl Trip {
    /// The process whose silence this trip is, if it is one.
    pub fn silent_role(&self) -> Option<Role> {
        match self {
            Trip::Stale { role, .. } => Some(*role),
            _ => None,
        }
    }

    /// A silence or a miss streak: the trips a stall of the host can cause.
    pub fn is_timing(&self) -> bool {
        matches!(self, Trip::Stale { .. } | Trip::MissStreak { .. })
    }

    /// The stall a timing trip names, µs (None: not a timing trip, or no stall reported).
    pub fn stall_us(&self) -> Option<u64> {
        match self {
            Trip::Stale { woke_late_us, .. } if *woke_late_us > 0 => Some(*woke_late_us),
            Trip::MissStreak { woke_late_us, late_total_us, .. } if (*woke_late_us).max(*late_total_us) > 0 => {
                Some((*woke_late_us).max(*late_total_us))
            }
            _ => None,
        }
    }

    /// A stable numeric code per reason (for messages and records).
    pub fn code(&self) -> u16 {
        match self {
            Trip::NonFinite(_) => 1,
            Trip::Torque { .. } => 2,
            Trip::Deflection { .. } => 3,
            Trip::LinkSpeed { .. } => 4,
            Trip::LinkPosition { .. } => 5,
            Trip::Disturbance { .. } => 6,
            Trip::Stale { .. } => 7,
            Trip::MissStreak { .. } => 8,
            Trip::EStop => 9,
            Trip::ControllerFault => 10,
            Trip::StartedMidRun { .. } => 11,
            Trip::DriveFault { .. } => 12,
            Trip::OtherAxis { .. } => 13,
        }
    }
}

impl std::fmt::Display for Trip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Trip::NonFinite(what) => write!(f, "non-finite {what}"),
            Trip::Torque { value, limit } => write!(f, "torque command {value:.4e} N m beyond ±{limit} N m"),
            Trip::Deflection { value, limit } => write!(f, "spring deflection {value:.4e} rad beyond ±{limit} rad"),
            Trip::LinkSpeed { value, limit } => write!(f, "link speed {value:.4e} rad/s beyond ±{limit} rad/s"),
            Trip::LinkPosition { value, min, max } => {
                write!(f, "link angle {value:.4e} rad outside [{min}, {max}] rad")
            }
            Trip::Disturbance { value, limit } => write!(f, "disturbance estimate {value:.4e} N m beyond ±{limit} N m"),
            Trip::Stale { role, cycles, woke_late_us: 0 } => {
                write!(f, "{} silent for {cycles} cycles (no stall reported: hung or dead)", role.name())
            }
            Trip::Stale { role, cycles, woke_late_us } => write!(
                f,
                "{} silent for {cycles} cycles: it woke {:.1} ms late (stalled or stopped)",
                role.name(),
                *woke_late_us as f64 / 1e3
            ),
            Trip::MissStreak { count, woke_late_us: 0, late_total_us: 0 } => {
                write!(f, "drive-io missed {count} deadlines in a row (no stall reported)")
            }
            Trip::MissStreak { count, woke_late_us, late_total_us } if late_total_us > woke_late_us => write!(
                f,
                "drive-io missed {count} deadlines in a row: {:.1} ms late in all, longest {:.1} ms",
                *late_total_us as f64 / 1e3,
                *woke_late_us as f64 / 1e3
            ),
            Trip::MissStreak { count, woke_late_us, .. } => {
                write!(f, "drive-io missed {count} deadlines in a row: a stall of {:.1} ms", *woke_late_us as f64 / 1e3)
            }
            Trip::EStop => write!(f, "operator e-stop"),
            Trip::ControllerFault => write!(f, "controller refused its input"),
            Trip::StartedMidRun { seq } => write!(f, "supervisor started mid-run (cycle {seq}): reset to enable"),
            Trip::DriveFault { code } => {
                write!(f, "drive fault, error code {code:#06x} (a reset sends the drive one fault reset)")
            }
            Trip::OtherAxis { axis } => write!(f, "axis `{axis}` tripped (trip_scope all)"),
        }
    }
}

/// What one cycle is checked on.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Inputs {
    /// Measured state.
    pub x: State,
    /// Torque command, N m.
    pub u_nm: f64,
}

/// The first limit `inputs` violate, if any (the disturbance estimate is
/// checked on its own, when it comes: [`check_disturbance`]).
pub fn check(limits: &SupervisorConfig, inputs: &Inputs) -> Option<Trip> {
    check_state(limits, &inputs.x).or_else(|| check_torque(limits, inputs.u_nm))
}

/// The first limit the measured state violates (non-finite, deflection, link
/// speed, link angle): the fast checks drive-io runs itself every cycle.
pub fn check_state(limits: &SupervisorConfig, x: &State) -> Option<Trip> {
    if !x.is_finite() {
        return Some(Trip::NonFinite("state"));
    }
    let deflection = x.q1_rad - x.q2_rad;
    if deflection.abs() > limits.deflection_max_rad {
        return Some(Trip::Deflection { value: deflection, limit: limits.deflection_max_rad });
    }
    if x.dq2_rad_s.abs() > limits.link_speed_max_rad_s {
        return Some(Trip::LinkSpeed { value: x.dq2_rad_s, limit: limits.link_speed_max_rad_s });
    }
    if x.q2_rad < limits.link_position_min_rad || x.q2_rad > limits.link_position_max_rad {
        return Some(Trip::LinkPosition {
            value: x.q2_rad,
            min: limits.link_position_min_rad,
            max: limits.link_position_max_rad,
        });
    }
    None
}

/// A torque command that is not finite or beyond the limit (drive-io checks it too).
pub fn check_torque(limits: &SupervisorConfig, u_nm: f64) -> Option<Trip> {
    if !u_nm.is_finite() {
        return Some(Trip::NonFinite("torque command"));
    }
    (u_nm.abs() > limits.torque_max_nm).then_some(Trip::Torque { value: u_nm, limit: limits.torque_max_nm })
}

/// A disturbance estimate that is not finite or implausibly large.
pub fn check_disturbance(limits: &SupervisorConfig, d: &DisturbanceTorques) -> Option<Trip> {
    if !all_finite(&[d.d1_nm, d.d2_nm, d.d2_dot_nm_s, d.d2_ddot_nm_s2]) {
        return Some(Trip::NonFinite("disturbance estimate"));
    }
    let worst = if d.d1_nm.abs() > d.d2_nm.abs() { d.d1_nm } else { d.d2_nm };
    (worst.abs() > limits.disturbance_max_nm)
        .then_some(Trip::Disturbance { value: worst, limit: limits.disturbance_max_nm })
}

/// A latched trip: once set, it stays until [`Latch::reset`] succeeds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Latch {
    trip: Option<Trip>,
}

impl Latch {
    /// Latch `condition` (the violation found this cycle) unless a trip is
    /// latched already; returns the latched trip (the first one), if any.
    pub fn update(&mut self, condition: Option<Trip>) -> Option<Trip> {
        if self.trip.is_none() {
            self.trip = condition;
        }
        self.trip
    }

    /// The latched trip.
    pub fn trip(&self) -> Option<Trip> {
        self.trip
    }

    /// A latched miss streak learns of more lateness over it, µs (the
    /// controller's, reported after the streak latched).
    pub fn add_streak_lateness(&mut self, late_us: u64) {
        if let Some(Trip::MissStreak { late_total_us, .. }) = &mut self.trip {
            *late_total_us += late_us;
        }
    }

    /// A timing trip learns how late `role` woke, µs: a silence of that
    /// role, or a miss streak (drive-io's own lateness or the controller's).
    pub fn explain_stall(&mut self, role: Role, woke_late_us: u64) {
        match &mut self.trip {
            Some(Trip::Stale { role: r, woke_late_us: late, .. }) if *r == role => *late = (*late).max(woke_late_us),
            Some(Trip::MissStreak { woke_late_us: late, .. }) if matches!(role, Role::DriveIo | Role::Controller) => {
                *late = (*late).max(woke_late_us)
            }
            _ => {}
        }
    }

    /// Torque enabled (no trip latched).
    pub fn enabled(&self) -> bool {
        self.trip.is_none()
    }

    /// Operator reset: clears the latch only if nothing is violated now
    /// (`condition` is this cycle's violation); otherwise returns it.
    pub fn reset(&mut self, condition: Option<Trip>) -> Result<(), Trip> {
        match condition {
            Some(t) => Err(t),
            None => {
                self.trip = None;
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::Config;

    #[test]
    fn an_axis_label_is_stored_once_per_name() {
        let a = axis_label("knee");
        assert_eq!(a, "knee");
        assert!(std::ptr::eq(a, axis_label(&String::from("knee"))));
        assert!(!std::ptr::eq(a, axis_label("hip")));
    }

    fn limits() -> SupervisorConfig {
        Config::default().supervisor
    }

    fn ok_inputs() -> Inputs {
        Inputs { x: State { q1_rad: 0.05, dq1_rad_s: 1.0, q2_rad: 0.01, dq2_rad_s: 0.5 }, u_nm: 0.01 }
    }

    #[test]
    fn each_limit_trips_with_its_reason() {
        let l = limits();
        assert_eq!(check(&l, &ok_inputs()), None);
        // (inputs, code, what the text must say: the quantity, and the value against the limit).
        let cases: Vec<(Inputs, u16, String)> = vec![
            (Inputs { u_nm: f64::NAN, ..ok_inputs() }, 1, "non-finite torque command".into()),
            (
                Inputs { x: State { q2_rad: f64::INFINITY, ..ok_inputs().x }, ..ok_inputs() },
                1,
                "non-finite state".into(),
            ),
            (
                Inputs { u_nm: -0.031, ..ok_inputs() },
                2,
                format!("torque command -3.1000e-2 N m beyond ±{} N m", l.torque_max_nm),
            ),
            (
                Inputs { x: State { q1_rad: 0.2, ..ok_inputs().x }, ..ok_inputs() },
                3,
                format!("spring deflection 1.9000e-1 rad beyond ±{} rad", l.deflection_max_rad),
            ),
            (
                Inputs { x: State { dq2_rad_s: -250.0, ..ok_inputs().x }, ..ok_inputs() },
                4,
                format!("link speed -2.5000e2 rad/s beyond ±{} rad/s", l.link_speed_max_rad_s),
            ),
            (
                Inputs { x: State { q1_rad: 10.5, q2_rad: 10.5, ..ok_inputs().x }, ..ok_inputs() },
                5,
                format!(
                    "link angle 1.0500e1 rad outside [{}, {}] rad",
                    l.link_position_min_rad, l.link_position_max_rad
                ),
            ),
        ];
        for (inputs, code, text) in cases {
            let t = check(&l, &inputs).expect("trip");
            assert_eq!(t.code(), code, "{t}");
            assert!(t.to_string().starts_with(&text), "{t:?} says {t}, expected it to start with {text:?}");
        }
    }

    #[test]
    fn a_bad_disturbance_estimate_trips_with_its_reason() {
        let l = limits();
        assert_eq!(check_disturbance(&l, &DisturbanceTorques::default()), None);
        let cases = [
            (DisturbanceTorques { d2_nm: 0.25, ..Default::default() }, 6, "disturbance estimate 2.5000e-1 N m beyond"),
            (
                DisturbanceTorques { d1_nm: -0.25, ..Default::default() },
                6,
                "disturbance estimate -2.5000e-1 N m beyond",
            ),
            (DisturbanceTorques { d2_dot_nm_s: f64::NAN, ..Default::default() }, 1, "non-finite disturbance estimate"),
        ];
        for (d, code, text) in cases {
            let t = check_disturbance(&l, &d).expect("trip");
            assert_eq!(t.code(), code, "{t}");
            assert!(t.to_string().starts_with(text), "{t:?} says {t}, expected it to start with {text:?}");
        }
    }

    #[test]
    fn trips_latch_until_a_reset_with_everything_clear() {
        let l = limits();
        let mut latch = Latch::default();
        let bad = Inputs { u_nm: 0.05, ..ok_inputs() };
        assert_eq!(latch.update(check(&l, &bad)).map(|t| t.code()), Some(2));
        // Clear again, but still latched; a second violation does not replace the first.
        assert!(latch.update(check(&l, &ok_inputs())).is_some());
        assert_eq!(latch.update(Some(Trip::EStop)).map(|t| t.code()), Some(2));
        assert!(!latch.enabled());
        // A reset while something is violated is refused.
        assert!(latch.reset(check(&l, &bad)).is_err());
        assert!(!latch.enabled());
        assert!(latch.reset(check(&l, &ok_inputs())).is_ok());
        assert!(latch.enabled());
    }

    proptest::proptest! {
        #[test]
        fn inputs_inside_every_limit_never_trip(
            q2 in -9.9_f64..9.9, defl in -0.149_f64..0.149, dq2 in -199.0_f64..199.0,
            u in -0.0299_f64..0.0299, d in -0.049_f64..0.049,
        ) {
            let inputs = Inputs {
                x: State { q1_rad: q2 + defl, dq1_rad_s: 3.0, q2_rad: q2, dq2_rad_s: dq2 },
                u_nm: u,
            };
            proptest::prop_assert_eq!(check(&limits(), &inputs), None);
            let d = DisturbanceTorques { d1_nm: d, d2_nm: -d, ..Default::default() };
            proptest::prop_assert_eq!(check_disturbance(&limits(), &d), None);
        }
    }
}
