//! One cycle of drive-io, the same in the process and in the in-process
//! harness and for every backend: sample x(k) and publish it, then finish
//! the period with the command of cycle k (or the fallback). The backend
//! behind it is an [`Actuator`]: the simulated plant, or the EtherCAT drive.

use sea_core::config::SafeState;
use sea_core::msg::{
    SafetyMsg, StateMsg, STATE_FLAG_CLAMPED, STATE_FLAG_DISABLED, STATE_FLAG_FALLBACK, STATE_FLAG_SAFE,
    STATE_FLAG_TRUTH,
};
use sea_core::Config;

use sea_core::State;

use crate::{Applied, SimPlant};

/// One cycle's measurement from an [`Actuator`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Measured state.
    pub x: State,
    /// Simulated truth `[q1, q1', q2, q2', F_spring, F_ext]` (simulated plant only).
    pub truth: Option<[f64; 6]>,
    /// Torque the drive reports it applied over the last period, N m
    /// (None: the one `apply` returned).
    pub u_applied_nm: Option<f64>,
    /// Extra `STATE_FLAG_*` bits (bus and drive faults).
    pub flags: u32,
    /// The drive's error code while it is in fault (0: none).
    pub drive_error: u32,
}

/// What drive-io's cycle drives: the simulated plant or a real drive.
pub trait Actuator {
    /// Measure at the start of a cycle.
    fn sample(&mut self) -> Sample;
    /// Finish the period: `before_nm` for the first `fraction` of it, then
    /// `after_nm`; `enabled` is false in the safe state (the torque is then
    /// zero or the damped stop, and a drive may be quick-stopped).
    fn apply(&mut self, before_nm: f64, after_nm: f64, fraction: f64, enabled: bool) -> Applied;
    /// The operator asked for a reset (a drive may get one fault-reset edge).
    fn operator_reset(&mut self) {}
}

impl Actuator for SimPlant {
    fn sample(&mut self) -> Sample {
        let truth = self.true_state();
        let f_spring = self.spring_torque_nm();
        let f_ext = self.contact_torque_nm();
        Sample {
            x: self.measure(),
            truth: Some([truth.q1_rad, truth.dq1_rad_s, truth.q2_rad, truth.dq2_rad_s, f_spring, f_ext]),
            u_applied_nm: None,
            flags: 0,
            drive_error: 0,
        }
    }

    fn apply(&mut self, before_nm: f64, after_nm: f64, fraction: f64, _enabled: bool) -> Applied {
        self.step_split(before_nm, after_nm, fraction)
    }
}

/// How a period ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Finish {
    /// The command of this cycle arrived after `fraction` of the period (0 = at once).
    Command {
        /// Torque, N m.
        u_nm: f64,
        /// Elapsed fraction of the period at arrival.
        fraction: f64,
    },
    /// No command in time: hold the last one for `hold_cycles`, then the safe state.
    Missed,
    /// No fresh enable from the supervisor: the safe state.
    Disabled,
}

/// drive-io's cycle logic around an actuator (the simulated plant by default).
#[derive(Debug, Clone)]
pub struct DriveStage<A = SimPlant> {
    actuator: A,
    hold_cycles: u32,
    torque_limit_nm: f64,
    enable_fresh_cycles: u64,
    safe_state: SafeState,
    damping_nms_per_rad: f64,
    measured_dq1_rad_s: f64,
    seq: u64,
    u_applied_nm: f64,
    last_command_nm: f64,
    held: u32,
    misses: u32,
    flags: u32,
}

impl DriveStage {
    /// The simulated plant, at rest at cycle 0.
    pub fn new(config: &Config) -> Self {
        Self::with_actuator(config, SimPlant::new(&config.plant, config.timing.sample_period_s))
    }
}

impl<A: Actuator> DriveStage<A> {
    /// The cycle logic of `config` around `actuator`, at cycle 0.
    pub fn with_actuator(config: &Config, actuator: A) -> Self {
        Self {
            actuator,
            hold_cycles: config.drive.hold_cycles,
            torque_limit_nm: config.drive.torque_limit_nm,
            enable_fresh_cycles: u64::from(config.drive.enable_fresh_cycles),
            safe_state: config.drive.safe_state,
            damping_nms_per_rad: config.drive.damping_nms_per_rad,
            measured_dq1_rad_s: 0.0,
            seq: 0,
            u_applied_nm: 0.0,
            last_command_nm: 0.0,
            held: 0,
            misses: 0,
            flags: 0,
        }
    }

    /// The cycle about to be sampled.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Deadline misses so far.
    pub fn misses(&self) -> u32 {
        self.misses
    }

    /// The actuator.
    pub fn actuator(&self) -> &A {
        &self.actuator
    }

    /// The actuator, mutable (e.g. to inject faults).
    pub fn actuator_mut(&mut self) -> &mut A {
        &mut self.actuator
    }

    /// Sample x(k) (and the simulated truth) at monotonic time `t_ns`.
    pub fn sample(&mut self, t_ns: u64) -> StateMsg {
        let s = self.actuator.sample();
        let x = s.x;
        self.measured_dq1_rad_s = x.dq1_rad_s;
        if let Some(u) = s.u_applied_nm {
            self.u_applied_nm = u;
        }
        StateMsg {
            seq: self.seq,
            t_ns,
            x: [x.q1_rad, x.dq1_rad_s, x.q2_rad, x.dq2_rad_s],
            u_applied_nm: self.u_applied_nm,
            truth: s.truth.unwrap_or_default(),
            flags: self.flags | s.flags | if s.truth.is_some() { STATE_FLAG_TRUTH } else { 0 },
            misses: self.misses,
            drive_error: s.drive_error,
            reserved: 0,
        }
    }

    /// Whether `safety` (the newest heartbeat received) enables torque in the current cycle.
    pub fn enabled_by(&self, safety: Option<&SafetyMsg>) -> bool {
        safety.is_some_and(|s| s.enable == 1 && s.seq <= self.seq && self.seq - s.seq <= self.enable_fresh_cycles)
    }

    /// How the current cycle ends given its command (torque, arrival
    /// fraction), if it came in time, and the newest safety heartbeat.
    pub fn decide(&self, command: Option<(f64, f64)>, safety: Option<&SafetyMsg>) -> Finish {
        match (self.enabled_by(safety), command) {
            (false, _) => Finish::Disabled,
            (true, Some((u_nm, fraction))) => Finish::Command { u_nm, fraction },
            (true, None) => Finish::Missed,
        }
    }

    /// The torque of the safe state now, N m.
    fn safe_torque_nm(&self) -> f64 {
        match self.safe_state {
            SafeState::ZeroTorque => 0.0,
            SafeState::Damped => self.clamp(-self.damping_nms_per_rad * self.measured_dq1_rad_s),
        }
    }

    /// drive-io's own clamp (a non-finite value passes on; the actuator applies zero for it).
    fn clamp(&self, u_nm: f64) -> f64 {
        if u_nm.is_finite() {
            u_nm.clamp(-self.torque_limit_nm, self.torque_limit_nm)
        } else {
            u_nm
        }
    }

    /// End cycle k: apply the period's torque and move to k+1.
    pub fn finish(&mut self, how: Finish) -> Applied {
        self.flags = 0;
        let applied = match how {
            Finish::Command { u_nm, fraction } => {
                self.held = 0;
                let u = self.clamp(u_nm);
                if u != u_nm && u_nm.is_finite() {
                    self.flags |= STATE_FLAG_CLAMPED;
                }
                // The previous command stays on until the new one arrives.
                let applied = self.actuator.apply(self.last_command_nm, u, fraction, true);
                self.last_command_nm = u;
                applied
            }
            Finish::Missed => {
                self.misses = self.misses.saturating_add(1);
                self.held = self.held.saturating_add(1);
                self.flags |= STATE_FLAG_FALLBACK;
                let (u, enabled) = if self.held <= self.hold_cycles {
                    (self.last_command_nm, true)
                } else {
                    self.flags |= STATE_FLAG_SAFE;
                    self.last_command_nm = 0.0;
                    (self.safe_torque_nm(), false)
                };
                self.actuator.apply(u, u, 0.0, enabled)
            }
            Finish::Disabled => {
                self.flags |= STATE_FLAG_SAFE | STATE_FLAG_DISABLED;
                self.last_command_nm = 0.0;
                let u = self.safe_torque_nm();
                self.actuator.apply(u, u, 0.0, false)
            }
        };
        self.u_applied_nm = applied.u_nm;
        self.seq += 1;
        applied
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enable(seq: u64) -> SafetyMsg {
        SafetyMsg { seq, enable: 1, ..Default::default() }
    }

    #[test]
    fn torque_needs_a_fresh_enable() {
        let c = Config::default();
        let mut d = DriveStage::new(&c);
        let cmd = Some((0.004, 0.0));
        assert_eq!(d.decide(cmd, None), Finish::Disabled);
        assert_eq!(d.decide(cmd, Some(&SafetyMsg { enable: 0, ..enable(0) })), Finish::Disabled);
        assert_eq!(d.decide(cmd, Some(&enable(0))), Finish::Command { u_nm: 0.004, fraction: 0.0 });
        assert_eq!(d.decide(None, Some(&enable(0))), Finish::Missed);
        // A heartbeat from the future (another stack's, a restarted drive-io) does not count.
        assert_eq!(d.decide(cmd, Some(&enable(1))), Finish::Disabled);
        for _ in 0..c.drive.enable_fresh_cycles {
            d.sample(0);
            d.finish(Finish::Command { u_nm: 0.0, fraction: 0.0 });
            assert!(d.enabled_by(Some(&enable(0))));
        }
        d.sample(0);
        d.finish(Finish::Command { u_nm: 0.0, fraction: 0.0 });
        assert!(!d.enabled_by(Some(&enable(0))), "stale after enable_fresh_cycles");
        d.finish(Finish::Disabled);
        let s = d.sample(0);
        assert_eq!(s.u_applied_nm, 0.0);
        assert_eq!(s.flags & (STATE_FLAG_SAFE | STATE_FLAG_DISABLED), STATE_FLAG_SAFE | STATE_FLAG_DISABLED);
    }

    #[test]
    fn drive_io_clamps_whatever_the_controller_sends() {
        let c = Config::load(None, &["drive.torque_limit_nm=0.01".into()]).unwrap();
        let mut d = DriveStage::new(&c);
        d.sample(0);
        d.finish(Finish::Command { u_nm: 0.5, fraction: 0.0 });
        let s = d.sample(0);
        assert_eq!(s.u_applied_nm, 0.01);
        assert!(s.flags & STATE_FLAG_CLAMPED != 0);
        d.finish(Finish::Command { u_nm: -0.5, fraction: 0.0 });
        assert_eq!(d.sample(0).u_applied_nm, -0.01);
        d.finish(Finish::Command { u_nm: f64::NAN, fraction: 0.0 });
        assert_eq!(d.sample(0).u_applied_nm, 0.0);
    }

    #[test]
    fn the_damped_stop_opposes_the_motor_velocity() {
        let c = Config::load(None, &["drive.safe_state=\"damped\"".into(), "drive.damping_nms_per_rad=1e-4".into()])
            .unwrap();
        let mut d = DriveStage::new(&c);
        // Spin the motor up, then lose the enable.
        for _ in 0..40 {
            d.sample(0);
            d.finish(Finish::Command { u_nm: 0.01, fraction: 0.0 });
        }
        let s = d.sample(0);
        assert!(s.x[1].abs() > 1.0, "motor moving: {}", s.x[1]);
        d.finish(Finish::Disabled);
        let s2 = d.sample(0);
        assert!((s2.u_applied_nm + 1e-4 * s.x[1]).abs() < 1e-12, "{} vs {}", s2.u_applied_nm, s.x[1]);
    }

    #[test]
    fn missed_commands_hold_then_drop_to_zero() {
        let c = Config::default();
        let mut d = DriveStage::new(&c);
        d.sample(0);
        d.finish(Finish::Command { u_nm: 0.004, fraction: 0.0 });
        for i in 1..=c.drive.hold_cycles {
            let s = d.sample(0);
            assert_eq!(s.u_applied_nm, 0.004, "cycle {i}");
            d.finish(Finish::Missed);
        }
        assert_eq!(d.sample(0).u_applied_nm, 0.004);
        d.finish(Finish::Missed);
        let s = d.sample(0);
        assert_eq!(s.u_applied_nm, 0.0);
        assert!(s.flags & STATE_FLAG_SAFE != 0 && s.flags & STATE_FLAG_FALLBACK != 0);
        assert_eq!(d.misses(), c.drive.hold_cycles + 1);
    }
}
