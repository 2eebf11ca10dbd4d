//! One cycle of drive-io, the same in the process and in the in-process
//! harness and for every backend: sample x(k) and publish it, then finish
//! the period with the command of cycle k (or the fallback). The backend
//! behind it is an [`Actuator`]: the simulated plant, or the EtherCAT drive.
//!
//! What protects the actuator never waits for another process:
//! - torque needs the supervisor's lease: the newest heartbeat enables and
//!   the cycle is at most its `lease_seq`;
//! - the fast limits (the supervisor's own rules: non-finite values,
//!   deflection, link speed and angle, the torque command) are checked here
//!   every cycle; a violation is the safe state at once, held until the
//!   supervisor (which sees the same violation and latches it) enables
//!   again after it;
//! - without a fresh command, the controller's horizon goes on,
//!   `u = u_ff - K (x - x_ref)` from the measured state, for
//!   `drive.command_budget_cycles`, then the safe state;
//! - drive-io's own clamp, whatever the controller sends.

use sea_core::config::{SafeState, SupervisorConfig};
use sea_core::msg::{
    HorizonMsg, SafetyMsg, StateMsg, COMMAND_FLAG_DISABLE, STATE_FLAG_CLAMPED, STATE_FLAG_DISABLED,
    STATE_FLAG_FALLBACK, STATE_FLAG_HORIZON, STATE_FLAG_LIMIT, STATE_FLAG_SAFE, STATE_FLAG_TRUTH,
};
use sea_core::Config;

use sea_core::State;

use plant::{Applied, SimPlant};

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
    /// No command in time: the horizon for up to the budget, then the safe state.
    Missed,
    /// No valid lease from the supervisor, or a limit violated, or the
    /// axis's application asked for torque off: the safe state.
    Disabled,
}

impl Finish {
    /// The same end, or the safe state when the command (flags
    /// `command_flags`) says its application asked for torque off
    /// ([`COMMAND_FLAG_DISABLE`]).
    pub fn unless_disabled(self, command_flags: u32) -> Finish {
        match self {
            Finish::Command { .. } if command_flags & COMMAND_FLAG_DISABLE != 0 => Finish::Disabled,
            f => f,
        }
    }
}

/// drive-io's cycle logic around an actuator (the simulated plant by default).
#[derive(Debug, Clone)]
pub struct DriveStage<A = SimPlant> {
    actuator: A,
    command_budget_cycles: u32,
    torque_limit_nm: f64,
    limits: SupervisorConfig,
    safe_state: SafeState,
    damping_nms_per_rad: f64,
    measured: State,
    seq: u64,
    u_applied_nm: f64,
    last_command_nm: f64,
    /// The torque the drive applies from this cycle's sample until its command arrives, N m.
    provisional_nm: f64,
    /// The newest horizon received.
    horizon: Option<HorizonMsg>,
    /// Cycles since the last fresh command.
    without_command: u32,
    /// The cycle drive-io's own limit check tripped in, until the supervisor enables after it.
    limit_trip: Option<u64>,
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
            command_budget_cycles: config.drive.command_budget_cycles,
            torque_limit_nm: config.drive.torque_limit_nm,
            limits: config.supervisor.clone(),
            safe_state: config.drive.safe_state,
            damping_nms_per_rad: config.drive.damping_nms_per_rad,
            measured: State::default(),
            seq: 0,
            u_applied_nm: 0.0,
            last_command_nm: 0.0,
            provisional_nm: 0.0,
            horizon: None,
            without_command: 0,
            limit_trip: None,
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

    /// How the last finished period ended (`STATE_FLAG_*` of drive-io's own; the next state carries them).
    pub fn period_flags(&self) -> u32 {
        self.flags
    }

    /// The actuator.
    pub fn actuator(&self) -> &A {
        &self.actuator
    }

    /// The actuator, mutable (e.g. to inject faults).
    pub fn actuator_mut(&mut self) -> &mut A {
        &mut self.actuator
    }

    /// `n` periods passed without a cycle (drive-io stalled): counted as misses.
    pub fn skipped(&mut self, n: u64) {
        self.misses = self.misses.saturating_add(n.min(u64::from(u32::MAX)) as u32);
    }

    /// A horizon from the controller: the newest one is kept; one for a cycle
    /// this drive-io has not reached cannot be from its controller and is ignored.
    pub fn offer_horizon(&mut self, h: &HorizonMsg) {
        if h.seq <= self.seq && self.horizon.is_none_or(|old| h.seq >= old.seq) {
            self.horizon = Some(*h);
        }
    }

    /// The horizon's torque for the current cycle at the measured state, if
    /// within the budget and covered.
    fn horizon_torque_nm(&self) -> Option<f64> {
        if self.without_command >= self.command_budget_cycles {
            return None;
        }
        self.horizon.and_then(|h| h.torque_nm(self.seq, &self.measured)).filter(|u| u.is_finite())
    }

    /// Sample x(k) (and the simulated truth) at monotonic time `t_ns`, due at `due_ns`.
    pub fn sample(&mut self, t_ns: u64, due_ns: u64) -> StateMsg {
        let s = self.actuator.sample();
        let x = s.x;
        self.measured = x;
        if let Some(u) = s.u_applied_nm {
            self.u_applied_nm = u;
        }
        if self.limits.enabled && self.limit_trip.is_none() && supervisor::check_state(&self.limits, &x).is_some() {
            self.limit_trip = Some(self.seq);
        }
        // Until this cycle's command arrives the drive goes on with the
        // horizon's torque for it (or, without one, the last command).
        self.provisional_nm = self.clamp(self.horizon_torque_nm().unwrap_or(self.last_command_nm));
        StateMsg {
            seq: self.seq,
            t_ns,
            due_ns,
            x: [x.q1_rad, x.dq1_rad_s, x.q2_rad, x.dq2_rad_s],
            u_applied_nm: self.u_applied_nm,
            truth: s.truth.unwrap_or_default(),
            flags: self.flags | s.flags | if s.truth.is_some() { STATE_FLAG_TRUTH } else { 0 },
            misses: self.misses,
            drive_error: s.drive_error,
            reserved: 0,
        }
    }

    /// Whether `safety` (the newest heartbeat received) leases torque for the
    /// current cycle, and no limit trip of drive-io's own holds.
    pub fn enabled_by(&self, safety: Option<&SafetyMsg>) -> bool {
        let leased = safety.is_some_and(|s| s.enable == 1 && s.seq <= self.seq && self.seq <= s.lease_seq);
        leased && self.limit_trip.is_none_or(|k| safety.is_some_and(|s| s.seq > k))
    }

    /// How the current cycle ends given its command (torque, arrival
    /// fraction), if it came in time, and the newest safety heartbeat. A
    /// command beyond the torque limit (or not finite) trips drive-io's own
    /// check; a heartbeat that enables after drive-io's trip clears it.
    pub fn decide(&mut self, command: Option<(f64, f64)>, safety: Option<&SafetyMsg>) -> Finish {
        if let Some((u, _)) = command {
            let bad = self.limits.enabled && supervisor::check_torque(&self.limits, u).is_some();
            if bad && self.limit_trip.is_none() {
                self.limit_trip = Some(self.seq);
            }
        }
        if let (Some(k), Some(s)) = (self.limit_trip, safety) {
            if s.enable == 1 && s.seq > k {
                self.limit_trip = None;
            }
        }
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
            SafeState::Damped => self.clamp(-self.damping_nms_per_rad * self.measured.dq1_rad_s),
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
        self.flags = if self.limit_trip.is_some() { STATE_FLAG_LIMIT } else { 0 };
        let applied = match how {
            Finish::Command { u_nm, fraction } => {
                self.without_command = 0;
                let u = self.clamp(u_nm);
                if u != u_nm && u_nm.is_finite() {
                    self.flags |= STATE_FLAG_CLAMPED;
                }
                // The provisional torque stays on until the command arrives.
                let applied = self.actuator.apply(self.provisional_nm, u, fraction, true);
                self.last_command_nm = u;
                applied
            }
            Finish::Missed => {
                self.misses = self.misses.saturating_add(1);
                self.flags |= STATE_FLAG_FALLBACK;
                let on_horizon = self.horizon_torque_nm().map(|u| self.clamp(u));
                self.without_command = self.without_command.saturating_add(1);
                match on_horizon {
                    Some(u) => {
                        self.flags |= STATE_FLAG_HORIZON;
                        self.actuator.apply(u, u, 0.0, true)
                    }
                    None => {
                        self.flags |= STATE_FLAG_SAFE;
                        self.last_command_nm = 0.0;
                        let u = self.safe_torque_nm();
                        self.actuator.apply(u, u, 0.0, false)
                    }
                }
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
    use sea_core::msg::HORIZON_CAPACITY;

    fn lease(seq: u64, until: u64) -> SafetyMsg {
        SafetyMsg { seq, enable: 1, lease_seq: until, ..Default::default() }
    }

    /// One cycle ending with `how`; the state sampled at its start.
    fn cycle(d: &mut DriveStage, how: Finish) -> StateMsg {
        let s = d.sample(0, 0);
        d.finish(how);
        s
    }

    #[test]
    fn torque_needs_a_lease() {
        let c = Config::default();
        let mut d = DriveStage::new(&c);
        let cmd = Some((0.004, 0.0));
        d.sample(0, 0);
        assert_eq!(d.decide(cmd, None), Finish::Disabled);
        assert_eq!(d.decide(cmd, Some(&SafetyMsg { enable: 0, ..lease(0, 10) })), Finish::Disabled);
        assert_eq!(d.decide(cmd, Some(&lease(0, 3))), Finish::Command { u_nm: 0.004, fraction: 0.0 });
        assert_eq!(d.decide(None, Some(&lease(0, 3))), Finish::Missed);
        // A heartbeat from the future (another stack's, a restarted drive-io) does not count.
        assert_eq!(d.decide(cmd, Some(&lease(1, 10))), Finish::Disabled);
        d.finish(Finish::Command { u_nm: 0.0, fraction: 0.0 });
        for _ in 1..=3 {
            assert!(d.enabled_by(Some(&lease(0, 3))));
            cycle(&mut d, Finish::Command { u_nm: 0.0, fraction: 0.0 });
        }
        assert!(!d.enabled_by(Some(&lease(0, 3))), "the lease ran out after cycle 3");
        cycle(&mut d, Finish::Disabled);
        let s = d.sample(0, 0);
        assert_eq!(s.u_applied_nm, 0.0);
        assert_eq!(s.flags & (STATE_FLAG_SAFE | STATE_FLAG_DISABLED), STATE_FLAG_SAFE | STATE_FLAG_DISABLED);
    }

    #[test]
    fn drive_io_clamps_whatever_the_controller_sends() {
        let c = Config::load(None, &["drive.torque_limit_nm=0.01".into()]).unwrap();
        let mut d = DriveStage::new(&c);
        cycle(&mut d, Finish::Command { u_nm: 0.5, fraction: 0.0 });
        let s = d.sample(0, 0);
        assert_eq!(s.u_applied_nm, 0.01);
        assert!(s.flags & STATE_FLAG_CLAMPED != 0);
        d.finish(Finish::Command { u_nm: -0.5, fraction: 0.0 });
        assert_eq!(d.sample(0, 0).u_applied_nm, -0.01);
        d.finish(Finish::Command { u_nm: f64::NAN, fraction: 0.0 });
        assert_eq!(d.sample(0, 0).u_applied_nm, 0.0);
    }

    #[test]
    fn the_damped_stop_opposes_the_motor_velocity() {
        let c = Config::load(None, &["drive.safe_state=\"damped\"".into(), "drive.damping_nms_per_rad=1e-4".into()])
            .unwrap();
        let mut d = DriveStage::new(&c);
        // Spin the motor up, then lose the enable.
        for _ in 0..40 {
            cycle(&mut d, Finish::Command { u_nm: 0.01, fraction: 0.0 });
        }
        let s = d.sample(0, 0);
        assert!(s.x[1].abs() > 1.0, "motor moving: {}", s.x[1]);
        d.finish(Finish::Disabled);
        let s2 = d.sample(0, 0);
        assert!((s2.u_applied_nm + 1e-4 * s.x[1]).abs() < 1e-12, "{} vs {}", s2.u_applied_nm, s.x[1]);
    }

    #[test]
    fn a_late_command_takes_over_from_the_horizon_at_its_arrival() {
        let c = Config::default();
        let mut d = DriveStage::new(&c);
        let mut h = HorizonMsg { seq: 0, len: 4, ..Default::default() };
        h.u_ff_nm[0] = 0.002;
        cycle(&mut d, Finish::Command { u_nm: 0.001, fraction: 0.0 });
        d.offer_horizon(&h);
        d.sample(0, 0);
        // The horizon's 2 mN m until a quarter of the period, then the command's 4: the period's average.
        let applied = d.finish(Finish::Command { u_nm: 0.004, fraction: 0.25 });
        assert!((applied.u_nm - (0.25 * 0.002 + 0.75 * 0.004)).abs() < 1e-15, "{}", applied.u_nm);
    }

    #[test]
    fn missed_commands_run_the_horizon_for_the_budget_then_the_safe_state() {
        let c = Config::default();
        let budget = u64::from(c.drive.command_budget_cycles);
        let mut d = DriveStage::new(&c);
        // The horizon of cycle 0's command: feed-forward rising 0.1 mN m per cycle, a gain on q1.
        let mut h =
            HorizonMsg { seq: 0, len: HORIZON_CAPACITY as u32, gain: [0.05, 0.0, 0.0, 0.0], ..Default::default() };
        for i in 0..HORIZON_CAPACITY {
            h.u_ff_nm[i] = 0.004 + 1e-4 * (i + 1) as f64;
            h.x_ref[i] = [0.001, 0.0, 0.0, 0.0];
        }
        cycle(&mut d, Finish::Command { u_nm: 0.004, fraction: 0.0 });
        d.offer_horizon(&h);
        // Cycles 1..=budget: the horizon's feedback law at the measured state.
        for k in 1..=budget {
            let s = d.sample(0, 0);
            if k > 1 {
                assert!(
                    s.flags & STATE_FLAG_HORIZON != 0 && s.flags & STATE_FLAG_SAFE == 0,
                    "cycle {k}: {:#x}",
                    s.flags
                );
            }
            let want = h.u_ff_nm[k as usize - 1] - 0.05 * (s.x[0] - 0.001);
            let applied = d.finish(Finish::Missed);
            assert!((applied.u_nm - want).abs() < 1e-15, "cycle {k}: {} vs {want}", applied.u_nm);
        }
        // Beyond the budget: the safe state, although the horizon would reach further.
        let s = cycle(&mut d, Finish::Missed);
        assert!(s.flags & STATE_FLAG_HORIZON != 0);
        let s = d.sample(0, 0);
        assert!(s.flags & STATE_FLAG_SAFE != 0 && s.u_applied_nm == 0.0, "{:#x}", s.flags);
        assert_eq!(u64::from(d.misses()), budget + 1);
        // The next command brings torque back at once.
        d.finish(Finish::Command { u_nm: 0.002, fraction: 0.0 });
        assert_eq!(d.sample(0, 0).u_applied_nm, 0.002);
    }

    #[test]
    fn a_limit_violation_is_the_safe_state_at_once_until_the_supervisor_enables_after_it() {
        let c = Config::load(None, &["supervisor.deflection_max_rad=0.01".into()]).unwrap();
        let mut d = DriveStage::new(&c);
        let mut k = 0;
        // Wind the spring up with torque until the deflection limit is crossed.
        let tripped = loop {
            let s = d.sample(0, 0);
            let f = d.decide(Some((0.02, 0.0)), Some(&lease(k, k + 24)));
            d.finish(f);
            k += 1;
            if f == Finish::Disabled {
                break s;
            }
            assert!(k < 2000, "the limit was never crossed");
        };
        assert!((tripped.x[0] - tripped.x[2]).abs() > 0.01, "tripped at the violation itself");
        // Leases decided before the trip do not enable; one decided after it does.
        for _ in 0..5 {
            d.sample(0, 0);
            let f = d.decide(Some((0.0, 0.0)), Some(&lease(tripped.seq, tripped.seq + 24)));
            assert_eq!(f, Finish::Disabled);
            assert_eq!(d.finish(f).u_nm, 0.0);
        }
        let s = d.sample(0, 0);
        assert!(s.flags & STATE_FLAG_LIMIT != 0 && s.flags & STATE_FLAG_SAFE != 0, "{:#x}", s.flags);
        let f = d.decide(Some((0.0, 0.0)), Some(&lease(s.seq, s.seq + 24)));
        assert_eq!(f, Finish::Command { u_nm: 0.0, fraction: 0.0 });
        // A command beyond the supervisor's torque limit trips as well.
        d.finish(f);
        let s = d.sample(0, 0);
        assert_eq!(d.decide(Some((0.05, 0.0)), Some(&lease(s.seq, s.seq + 24))), Finish::Disabled);
    }
}
