//! One cycle of the supervisor, the same in the process and in the
//! in-process harness. Messages are checked as they arrive (non-finite
//! values, limits); on each state x(k) the stage also checks the state, the
//! age of every process's newest message (in cycles) and drive-io's miss
//! streak, latches the first violation and answers with the heartbeat of
//! cycle k. With drive-io silent, [`SupervisorStage::on_silence`] keeps the
//! heartbeat going (disabled).

use sea_core::config::{ObserverLoss, SupervisorConfig};
use sea_core::msg::{
    CommandMsg, EstimateMsg, OperatorAction, OperatorMsg, Role, SafetyMsg, StateMsg, Text, OPERATOR_DONE,
    OPERATOR_REFUSED, SAFETY_FLAG_DEGRADED, SAFETY_FLAG_ESTOP, STATE_FLAG_DRIVE_FAULT, STATE_FLAG_FALLBACK,
};
use sea_core::{Config, NominalModel};

use crate::{check, Inputs, Latch, Trip};

/// The supervisor's per-cycle logic.
#[derive(Debug, Clone)]
pub struct SupervisorStage {
    limits: SupervisorConfig,
    model: NominalModel,
    latch: Latch,
    trip_seq: u64,
    /// Newest seq seen from the observer and the controller (since the current drive-io run began).
    estimate_seq: Option<u64>,
    command_seq: Option<u64>,
    /// First cycle of the current drive-io run (ages count from it before a first message).
    run_start: u64,
    last_state: Option<StateMsg>,
    /// A violation found in a message since the last cycle.
    pending: Option<Trip>,
    last_command_u_nm: f64,
    miss_streak: u32,
    operator_request_id: u64,
    operator_result: u32,
    operator_text: Text,
    estop: bool,
    silent_cycles: u64,
    /// A reset whose only obstacle was a drive fault: (request id, last cycle
    /// to wait for the drive to leave Fault after its fault-reset edge).
    reset_waiting: Option<(u64, u64)>,
}

/// Cycles a reset waits for the drive to leave Fault (drive-io sends it the
/// fault-reset edge on the same request), 25 ms at 2 kHz.
const DRIVE_RESET_WAIT_CYCLES: u64 = 50;

impl SupervisorStage {
    /// A supervisor with nothing seen yet.
    pub fn new(config: &Config) -> Self {
        Self {
            limits: config.supervisor.clone(),
            model: config.nominal,
            latch: Latch::default(),
            trip_seq: 0,
            estimate_seq: None,
            command_seq: None,
            run_start: 0,
            last_state: None,
            pending: None,
            last_command_u_nm: 0.0,
            miss_streak: 0,
            operator_request_id: 0,
            operator_result: 0,
            operator_text: Text::default(),
            estop: false,
            silent_cycles: 0,
            reset_waiting: None,
        }
    }

    /// The latched trip and the cycle it latched in.
    pub fn trip(&self) -> Option<(u64, Trip)> {
        self.latch.trip().map(|t| (self.trip_seq, t))
    }

    fn note(&mut self, violation: Option<Trip>) {
        if self.pending.is_none() {
            self.pending = violation;
        }
    }

    /// An estimate arrived.
    pub fn on_estimate(&mut self, e: &EstimateMsg) {
        self.estimate_seq = Some(self.estimate_seq.map_or(e.seq, |s| s.max(e.seq)));
        if let Some(d) = e.torques(&self.model) {
            let values = [d.d1_nm, d.d2_nm, d.d2_dot_nm_s, d.d2_ddot_nm_s2];
            if values.iter().any(|v| !v.is_finite()) {
                self.note(Some(Trip::NonFinite("disturbance estimate")));
            } else if let Some(x) = self.last_state.map(|s| s.state()) {
                let inputs = Inputs { x, u_nm: self.last_command_u_nm, disturbance: Some(d) };
                self.note(check(&self.limits, &inputs));
            }
        }
    }

    /// A command arrived.
    pub fn on_command(&mut self, c: &CommandMsg) {
        self.command_seq = Some(self.command_seq.map_or(c.seq, |s| s.max(c.seq)));
        let head = [c.u_nm, c.y_rad];
        let mut values = head.iter().chain(&c.f_des).chain(&c.x_ref);
        if c.fault != 0 {
            self.note(Some(Trip::ControllerFault));
        } else if values.any(|v| !v.is_finite()) {
            self.note(Some(Trip::NonFinite("torque command")));
        } else if c.u_nm.abs() > self.limits.torque_max_nm {
            self.note(Some(Trip::Torque { value: c.u_nm, limit: self.limits.torque_max_nm }));
        }
        self.last_command_u_nm = c.u_nm;
    }

    /// An operator request arrived; it is answered in the next heartbeat.
    pub fn on_operator(&mut self, r: &OperatorMsg) {
        let waiting = self.reset_waiting.is_some_and(|(id, _)| id == r.request_id);
        if r.request_id == 0 || r.request_id == self.operator_request_id || waiting {
            return;
        }
        self.reset_waiting = None;
        let previous = self.operator_request_id;
        self.operator_request_id = r.request_id;
        match r.action {
            a if a == OperatorAction::EStop as u32 => {
                self.estop = true;
                self.note(Some(Trip::EStop));
                self.operator_result = OPERATOR_DONE;
                self.operator_text = Text::new("e-stop latched");
            }
            a if a == OperatorAction::Reset as u32 => {
                self.estop = false;
                match self.latch.reset(self.condition_now()) {
                    Ok(()) => {
                        self.pending = None;
                        self.operator_result = OPERATOR_DONE;
                        self.operator_text = Text::new("reset: torque enabled");
                    }
                    Err(Trip::DriveFault { .. }) => {
                        // Answered once the drive has left Fault (or the wait is over).
                        let k = self.last_state.map_or(0, |s| s.seq);
                        self.reset_waiting = Some((r.request_id, k + DRIVE_RESET_WAIT_CYCLES));
                        self.operator_request_id = previous;
                    }
                    Err(t) => {
                        self.operator_result = OPERATOR_REFUSED;
                        self.operator_text = Text::new(&format!("reset refused: {t}"));
                    }
                }
            }
            other => {
                self.operator_result = OPERATOR_REFUSED;
                self.operator_text = Text::new(&format!("unknown operator action {other}"));
            }
        }
    }

    /// Age in cycles at cycle `k` of the newest message with seq `seen`.
    fn age(&self, seen: Option<u64>, k: u64) -> u64 {
        // A cycle's estimate and command come after its state, so the newest
        // one expected when x(k) is sampled is that of k-1.
        let newest_expected = k.saturating_sub(1);
        let last = seen.filter(|&s| s >= self.run_start).unwrap_or(self.run_start.saturating_sub(1));
        newest_expected.saturating_sub(last)
    }

    /// Observer and controller ages at cycle k, and what they mean.
    fn stale_now(&self, k: u64) -> (Option<Trip>, u32, bool) {
        let limit = u64::from(self.limits.stale_cycles);
        let mut stale_roles = 0;
        let mut trip = None;
        let mut degraded = false;
        // The first cycles of a run: nobody can have answered yet.
        let grace = k < self.run_start + limit;
        for (role, seen) in [(Role::Controller, self.command_seq), (Role::Observer, self.estimate_seq)] {
            let age = self.age(seen, k);
            if !grace && age > limit {
                stale_roles |= role.bit();
                if role == Role::Observer && self.limits.observer_loss == ObserverLoss::Continue {
                    degraded = true;
                } else if trip.is_none() {
                    trip = Some(Trip::Stale { role, cycles: age });
                }
            }
        }
        (trip, stale_roles, degraded)
    }

    /// Everything violated right now (for a reset), ignoring what is latched.
    fn condition_now(&self) -> Option<Trip> {
        if self.estop {
            return Some(Trip::EStop);
        }
        if self.silent_cycles > u64::from(self.limits.stale_cycles) {
            return Some(Trip::Stale { role: Role::DriveIo, cycles: self.silent_cycles });
        }
        let state = self.last_state?;
        let inputs = Inputs { x: state.state(), u_nm: self.last_command_u_nm, disturbance: None };
        check(&self.limits, &inputs).or(drive_fault(&state)).or(self.stale_now(state.seq).0)
    }

    /// The heartbeat of cycle `state.seq`, stamped `t_ns`.
    pub fn on_state(&mut self, state: &StateMsg, t_ns: u64) -> SafetyMsg {
        let k = state.seq;
        if self.last_state.is_some_and(|s| k <= s.seq) {
            // drive-io restarted: a new run, the others re-seed and answer again.
            self.run_start = k;
            self.estimate_seq = None;
            self.command_seq = None;
        } else if self.last_state.is_none() {
            self.run_start = k;
            if k > u64::from(self.limits.stale_cycles) {
                self.note(Some(Trip::StartedMidRun { seq: k }));
            }
        }
        self.last_state = Some(*state);
        self.silent_cycles = 0;
        self.miss_streak = if state.flags & STATE_FLAG_FALLBACK != 0 { self.miss_streak + 1 } else { 0 };
        let inputs = Inputs { x: state.state(), u_nm: self.last_command_u_nm, disturbance: None };
        let mut condition = self.pending.take();
        if !state.u_applied_nm.is_finite() {
            condition = condition.or(Some(Trip::NonFinite("applied torque")));
        }
        condition = condition.or(check(&self.limits, &inputs)).or(drive_fault(state));
        let (stale, stale_roles, degraded) = self.stale_now(k);
        condition = condition.or(stale);
        if self.miss_streak >= self.limits.miss_streak_max {
            condition = condition.or(Some(Trip::MissStreak { count: self.miss_streak }));
        }
        self.resolve_waiting_reset(k);
        self.heartbeat(k, t_ns, condition, stale_roles, degraded)
    }

    /// A reset waiting for the drive: done once nothing holds any more,
    /// refused when another condition holds or the wait is over.
    fn resolve_waiting_reset(&mut self, k: u64) {
        let Some((id, until)) = self.reset_waiting else { return };
        let refusal = match self.condition_now() {
            None => match self.latch.reset(None) {
                Ok(()) => None,
                Err(t) => Some(format!("reset refused: {t}")),
            },
            Some(Trip::DriveFault { .. }) if k <= until => return,
            Some(t @ Trip::DriveFault { .. }) => Some(format!("reset refused: {t} (the drive stayed in Fault)")),
            Some(t) => Some(format!("reset refused: {t}")),
        };
        self.reset_waiting = None;
        self.operator_request_id = id;
        match refusal {
            None => {
                self.pending = None;
                self.operator_result = OPERATOR_DONE;
                self.operator_text = Text::new("reset: torque enabled (the drive left Fault)");
            }
            Some(text) => {
                self.operator_result = OPERATOR_REFUSED;
                self.operator_text = Text::new(&text);
            }
        }
    }

    /// drive-io published nothing for `cycles` cycles (by the wall clock):
    /// the heartbeat continues, counting cycles on from the last state.
    pub fn on_silence(&mut self, cycles: u64, t_ns: u64) -> SafetyMsg {
        self.silent_cycles = cycles;
        let k = self.last_state.map_or(0, |s| s.seq) + cycles;
        let condition = self.pending.take().or_else(|| {
            (cycles > u64::from(self.limits.stale_cycles)).then_some(Trip::Stale { role: Role::DriveIo, cycles })
        });
        let stale = if cycles > u64::from(self.limits.stale_cycles) { Role::DriveIo.bit() } else { 0 };
        self.heartbeat(k, t_ns, condition, stale, false)
    }

    fn heartbeat(&mut self, k: u64, t_ns: u64, condition: Option<Trip>, stale_roles: u32, degraded: bool) -> SafetyMsg {
        let checking = self.limits.enabled || self.estop;
        let was = self.latch.trip();
        let trip = if checking { self.latch.update(condition) } else { self.latch.trip() };
        if was.is_none() && trip.is_some() {
            self.trip_seq = k;
        }
        let mut flags = 0;
        if degraded {
            flags |= SAFETY_FLAG_DEGRADED;
        }
        if self.estop {
            flags |= SAFETY_FLAG_ESTOP;
        }
        let text = match trip {
            Some(t) => Text::new(&t.to_string()),
            None => self.operator_text,
        };
        SafetyMsg {
            seq: k,
            t_ns,
            enable: u32::from(trip.is_none()),
            trip_code: trip.map_or(0, |t| u32::from(t.code())),
            trip_seq: if trip.is_some() { self.trip_seq } else { 0 },
            stale_roles,
            flags,
            operator_request_id: self.operator_request_id,
            operator_result: self.operator_result,
            reserved: 0,
            text,
        }
    }
}

/// The drive's fault, if `state` reports one.
fn drive_fault(state: &StateMsg) -> Option<Trip> {
    (state.flags & STATE_FLAG_DRIVE_FAULT != 0).then_some(Trip::DriveFault { code: state.drive_error as u16 })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults with a short staleness limit (3 cycles), so the cycle numbers below are fixed.
    fn config() -> Config {
        Config::load(None, &["supervisor.stale_cycles=3".into()]).unwrap()
    }

    fn state(seq: u64) -> StateMsg {
        StateMsg { seq, x: [0.01, 0.0, 0.0, 0.0], ..Default::default() }
    }

    fn estimate(seq: u64) -> EstimateMsg {
        EstimateMsg { seq, valid: 1, ..Default::default() }
    }

    fn command(seq: u64) -> CommandMsg {
        CommandMsg { seq, u_nm: 0.001, ..Default::default() }
    }

    /// Run cycles `from..to` with the given processes answering.
    fn run(s: &mut SupervisorStage, from: u64, to: u64, observer: bool, controller: bool) -> SafetyMsg {
        let mut last = SafetyMsg::default();
        for k in from..to {
            last = s.on_state(&state(k), k);
            if observer {
                s.on_estimate(&estimate(k));
            }
            if controller {
                s.on_command(&command(k));
            }
        }
        last
    }

    #[test]
    fn a_healthy_loop_is_enabled_every_cycle() {
        let mut s = SupervisorStage::new(&config());
        for k in 0..100 {
            let h = s.on_state(&state(k), k);
            assert_eq!((h.seq, h.enable, h.trip_code, h.stale_roles), (k, 1, 0, 0), "cycle {k}");
            s.on_estimate(&estimate(k));
            s.on_command(&command(k));
        }
    }

    #[test]
    fn a_silent_controller_trips_after_stale_cycles() {
        let c = config();
        let n = u64::from(c.supervisor.stale_cycles);
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 10, true, true);
        // The controller's last command is of cycle 9, the one expected at cycle k is
        // of k - 1: its age at cycle k is k - 10, n + 1 at cycle 11 + n.
        let h = run(&mut s, 10, 11 + n, true, false);
        assert_eq!(h.enable, 1, "age n is still fresh");
        let h = run(&mut s, 11 + n, 12 + n, true, false);
        assert_eq!((h.enable, h.trip_code, h.trip_seq), (0, 7, 11 + n));
        assert_eq!(h.text.as_string(), format!("controller silent for {} cycles", n + 1));
        assert!(h.stale_roles & Role::Controller.bit() != 0);
        // It comes back: still latched until a reset, which is then accepted.
        let h = run(&mut s, 12 + n, 20, true, true);
        assert_eq!(h.enable, 0);
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::Reset as u32, ..Default::default() });
        let h = run(&mut s, 20, 21, true, true);
        assert_eq!((h.enable, h.operator_request_id, h.operator_result), (1, 1, OPERATOR_DONE));
    }

    #[test]
    fn a_reset_is_refused_while_a_condition_holds() {
        let mut s = SupervisorStage::new(&config());
        run(&mut s, 0, 10, true, false);
        let h = run(&mut s, 10, 11, true, false);
        assert_eq!(h.trip_code, 7);
        s.on_operator(&OperatorMsg { request_id: 5, action: OperatorAction::Reset as u32, ..Default::default() });
        let h = run(&mut s, 11, 12, true, false);
        assert_eq!((h.enable, h.operator_result), (0, OPERATOR_REFUSED));
        assert!(h.text.as_string().starts_with("controller silent"), "{}", h.text.as_string());
        // The same request id again is ignored; a new one after recovery succeeds.
        run(&mut s, 12, 14, true, true);
        s.on_operator(&OperatorMsg { request_id: 6, action: OperatorAction::Reset as u32, ..Default::default() });
        assert_eq!(run(&mut s, 14, 15, true, true).enable, 1);
    }

    #[test]
    fn observer_loss_follows_the_policy() {
        for (policy, enable, degraded) in [("trip", 0, 0), ("continue", 1, SAFETY_FLAG_DEGRADED)] {
            let sets = [format!("supervisor.observer_loss=\"{policy}\""), "supervisor.stale_cycles=3".into()];
            let c = Config::load(None, &sets).unwrap();
            let mut s = SupervisorStage::new(&c);
            run(&mut s, 0, 10, true, true);
            let h = run(&mut s, 10, 20, false, true);
            assert_eq!((h.enable, h.flags & SAFETY_FLAG_DEGRADED), (enable, degraded), "{policy}");
            assert!(h.stale_roles & Role::Observer.bit() != 0);
        }
    }

    #[test]
    fn a_silent_drive_io_disables_and_a_restarted_one_gets_a_grace() {
        let c = config();
        let n = u64::from(c.supervisor.stale_cycles);
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 50, true, true);
        assert_eq!(s.on_silence(n, 0).enable, 1);
        let h = s.on_silence(n + 1, 0);
        assert_eq!((h.enable, h.trip_code, h.seq), (0, 7, 49 + n + 1));
        assert!(h.text.as_string().starts_with("drive-io silent"));
        // drive-io restarts from seq 0; observer and controller answer again.
        let h = run(&mut s, 0, 10, true, true);
        assert_eq!((h.enable, h.stale_roles), (0, 0), "latched, nothing stale");
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::Reset as u32, ..Default::default() });
        assert_eq!(run(&mut s, 10, 11, true, true).enable, 1);
    }

    #[test]
    fn nan_in_any_message_trips() {
        let c = config();
        type Poison = Box<dyn Fn(&mut SupervisorStage)>;
        let poison: [Poison; 4] = [
            Box::new(|s| s.on_estimate(&EstimateMsg { dis: [0.0, f64::NAN, 0.0, 0.0], ..estimate(5) })),
            Box::new(|s| s.on_command(&CommandMsg { u_nm: f64::NAN, ..command(5) })),
            Box::new(|s| s.on_command(&CommandMsg { x_ref: [0.0, f64::INFINITY, 0.0, 0.0], ..command(5) })),
            Box::new(|s| {
                s.on_state(&StateMsg { x: [f64::NAN, 0.0, 0.0, 0.0], ..state(6) }, 0);
            }),
        ];
        for (i, p) in poison.iter().enumerate() {
            let mut s = SupervisorStage::new(&c);
            run(&mut s, 0, 6, true, true);
            p(&mut s);
            let h = run(&mut s, 6, 8, true, true);
            assert_eq!((h.enable, h.trip_code), (0, 1), "case {i}: {}", h.text.as_string());
        }
    }

    #[test]
    fn a_supervisor_started_mid_run_waits_for_a_reset() {
        let mut s = SupervisorStage::new(&config());
        let h = run(&mut s, 1000, 1001, true, true);
        assert_eq!((h.enable, h.trip_code), (0, 11));
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::Reset as u32, ..Default::default() });
        assert_eq!(run(&mut s, 1001, 1002, true, true).enable, 1);
    }

    #[test]
    fn estop_latches_and_reset_clears_it() {
        let mut s = SupervisorStage::new(&config());
        run(&mut s, 0, 5, true, true);
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::EStop as u32, ..Default::default() });
        let h = run(&mut s, 5, 6, true, true);
        assert_eq!((h.enable, h.trip_code, h.flags & SAFETY_FLAG_ESTOP), (0, 9, SAFETY_FLAG_ESTOP));
        s.on_operator(&OperatorMsg { request_id: 2, action: OperatorAction::Reset as u32, ..Default::default() });
        assert_eq!(run(&mut s, 6, 7, true, true).enable, 1);
    }

    #[test]
    fn a_drive_fault_trips_with_its_code_and_a_reset_waits_for_the_drive() {
        let mut s = SupervisorStage::new(&config());
        run(&mut s, 0, 5, true, true);
        let faulted = |k| StateMsg { flags: STATE_FLAG_DRIVE_FAULT, drive_error: 0x2310, ..state(k) };
        let cycle = |s: &mut SupervisorStage, st: StateMsg| {
            let h = s.on_state(&st, 0);
            s.on_estimate(&estimate(st.seq));
            s.on_command(&command(st.seq));
            h
        };
        let h = cycle(&mut s, faulted(5));
        assert_eq!((h.enable, h.trip_code), (0, 12));
        assert!(h.text.as_string().contains("0x2310"), "{}", h.text.as_string());
        // A reset while the drive still reports Fault waits (drive-io sends the
        // drive its fault-reset edge on the same request); no answer yet.
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::Reset as u32, ..Default::default() });
        let h = cycle(&mut s, faulted(6));
        assert_eq!((h.enable, h.operator_request_id), (0, 0));
        // The drive leaves Fault: the same request enables torque.
        let h = cycle(&mut s, state(7));
        assert_eq!((h.enable, h.operator_request_id, h.operator_result), (1, 1, OPERATOR_DONE));
        // A drive that stays in Fault: the reset is refused after the wait.
        let mut k = 8;
        cycle(&mut s, faulted(k));
        s.on_operator(&OperatorMsg { request_id: 2, action: OperatorAction::Reset as u32, ..Default::default() });
        let mut h = cycle(&mut s, faulted(k + 1));
        while h.operator_request_id != 2 && k < 200 {
            k += 1;
            h = cycle(&mut s, faulted(k + 1));
        }
        assert_eq!((h.enable, h.operator_result), (0, OPERATOR_REFUSED));
        assert!(k - 8 >= DRIVE_RESET_WAIT_CYCLES - 1, "waited {} cycles", k - 8);
        // While tripped the heartbeat's text is the trip's (the refusal names it).
        assert!(h.text.as_string().contains("0x2310"), "{}", h.text.as_string());
    }

    #[test]
    fn a_streak_of_misses_trips() {
        let c = config();
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 5, true, true);
        let mut h = SafetyMsg::default();
        for k in 5..5 + u64::from(c.supervisor.miss_streak_max) {
            h = s.on_state(&StateMsg { flags: STATE_FLAG_FALLBACK, ..state(k) }, 0);
            s.on_estimate(&estimate(k));
            s.on_command(&command(k));
        }
        assert_eq!((h.enable, h.trip_code), (0, 8));
    }
}
