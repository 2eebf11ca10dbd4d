//! One cycle of the supervisor, the same in the process and in the
//! in-process harness. Messages are checked as they arrive (non-finite
//! values, limits, the disturbance the controller compensates); on each
//! state x(k) the stage also checks the state, the age of every process's
//! newest message (in cycles) and drive-io's miss streak, latches the first
//! violation and answers with the heartbeat of cycle k, whose enable is a
//! lease of `supervisor.lease_cycles` cycles.
//!
//! Budgets, not luck: a process silent for `supervisor.stale_cycles` is
//! flagged stale (detection); it trips only beyond the budget another role
//! covers it for — the controller beyond `drive.command_budget_cycles`
//! (drive-io runs on its horizon meanwhile), the observer beyond
//! `supervisor.observer_budget_cycles` (the controller covers for it),
//! drive-io beyond `supervisor.drive_io_budget_cycles` (by the wall clock,
//! [`SupervisorStage::on_silence`]). A process that comes back reports how
//! late it woke ([`SupervisorStage::on_status`]): a trip for its silence then
//! says whether it was stalled (the machine, or a stop) or never came back
//! (a hang or a death), and a stale spell below the budget is reported once
//! ([`SupervisorStage::take_stall`]).

use sea_core::config::{Arm, ObserverLoss, SupervisorConfig};
use sea_core::model::all_finite;
use sea_core::msg::{
    CommandMsg, OperatorAction, OperatorMsg, PredictionMsg, Role, SafetyMsg, StateMsg, StatusMsg, Text, OPERATOR_DONE,
    OPERATOR_REFUSED, SAFETY_FLAG_ARMING, SAFETY_FLAG_DEGRADED, SAFETY_FLAG_ESTOP, SAFETY_FLAG_EXPLAINED,
    STATE_FLAG_DRIVE_FAULT, STATE_FLAG_END, STATE_FLAG_FALLBACK,
};
use sea_core::Config;

use crate::{check, check_disturbance, check_torque, Inputs, Latch, Trip};

/// The roles whose silence the supervisor judges, in [`SupervisorStage::stale_since`] order.
const WATCHED: [Role; 3] = [Role::DriveIo, Role::Observer, Role::Controller];

/// A stale spell of one process that ended without a trip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stall {
    /// The process.
    pub role: Role,
    /// How long it was silent, cycles.
    pub cycles: u64,
    /// How late it reported waking, µs (0: no report).
    pub woke_late_us: u64,
}

impl Stall {
    /// What an arming wait says of it: how late the role woke if it said, else
    /// that it is silent (without a count, so the text changes only with the reason).
    fn arming_text(&self) -> String {
        match self.woke_late_us {
            0 => format!("{} silent", self.role.name()),
            us => format!("{} woke {:.1} ms late", self.role.name(), us as f64 / 1e3),
        }
    }
}

impl std::fmt::Display for Stall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} was silent for {} cycles", self.role.name(), self.cycles)?;
        match self.woke_late_us {
            0 => write!(f, " (no lateness reported)"),
            us => write!(f, ": it woke {:.1} ms late", us as f64 / 1e3),
        }
    }
}

/// Where the stage is in arming: torque waits until every role has kept
/// its deadlines for `supervisor.arm_cycles` in a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arming {
    /// Torque is enabled while nothing is latched (today's rules).
    Armed,
    /// Counting clean cycles since this cycle (None: from the first state).
    Arming {
        /// The first cycle of the current clean run.
        since: Option<u64>,
    },
    /// `arm = "on_reset"`: waiting for an operator reset.
    AwaitingReset,
}

/// The supervisor's per-cycle logic.
#[derive(Debug, Clone)]
pub struct SupervisorStage {
    limits: SupervisorConfig,
    latch: Latch,
    trip_seq: u64,
    /// Newest seq seen from the observer and the controller (since the current drive-io run began).
    prediction_seq: Option<u64>,
    command_seq: Option<u64>,
    /// First cycle of the current drive-io run (ages count from it before a first message).
    run_start: u64,
    /// Sample instant of that cycle, monotonic ns (what tells a message of an old run).
    run_start_t_ns: u64,
    last_state: Option<StateMsg>,
    /// A violation found in a message, and the first cycle whose heartbeat
    /// latches it: the one after the message's own (0: the next heartbeat).
    /// So what is latched when does not depend on whether a message came
    /// just before or just after the state (the harness's order, and
    /// lockstep's, byte for byte).
    pending: Option<(u64, Trip)>,
    /// The newest two commands, newest first: (seq, torque N m).
    commands: [Option<(u64, f64)>; 2],
    miss_streak: u32,
    operator_request_id: u64,
    operator_result: u32,
    operator_text: Text,
    estop: bool,
    silent_cycles: u64,
    /// The lease of the last heartbeat that enabled torque.
    lease_seq: u64,
    /// Budgets: cycles of silence that trip, per role in `WATCHED` order.
    budgets: [u64; 3],
    /// Per role in `WATCHED` order: the longest age of its current stale spell.
    stale_since: [u64; 3],
    /// Per role: the worst lateness it reported since its spell began, µs.
    late_us: [u64; 3],
    /// Per role: a spell that ended without a trip, and the last cycle to
    /// wait for the process's lateness report before it is given out anyway.
    stalls: [Option<(Stall, u64)>; 3],
    /// A reset whose only obstacle was a drive fault: (request id, last cycle
    /// to wait for the drive to leave Fault after its fault-reset edge).
    reset_waiting: Option<(u64, u64)>,
    /// Put before the texts of trips and answers: the axis's name in a robot (`"knee: "`), else empty.
    label: String,
    /// Arming (armed from the start unless [`Self::arming`] asks for it).
    arming: Arming,
    /// Clean cycles in a row that arm.
    arm_cycles: u64,
    /// The stall that last restarted arming (its text is the heartbeat's while arming).
    arm_wait: Option<Stall>,
    /// The cycle torque was last armed at.
    armed_seq: Option<u64>,
    /// The sample period, µs (stalls are judged against budgets in time).
    period_us: f64,
    /// The longest stall measured over the current miss streak, µs.
    streak_late_us: u64,
    /// How late drive-io woke over the current miss streak together, and
    /// how late the controller reported waking meanwhile, µs.
    streak_late_sum_us: u64,
    /// The last cycle a controller's report still explains a latched miss
    /// streak in (a streak's length after it latched).
    streak_explain_until: u64,
    /// An operator answer not yet sent: the next heartbeat carries its text
    /// whatever arming says meanwhile.
    answer_due: bool,
}

/// Cycles a stall waits for the process's lateness report (a status period at 2 kHz).
const STALL_REPORT_WAIT_CYCLES: u64 = 200;

/// Cycles a reset waits for the drive to leave Fault (drive-io sends it the
/// fault-reset edge on the same request), 25 ms at 2 kHz.
const DRIVE_RESET_WAIT_CYCLES: u64 = 50;

/// The first cycles of a run in which nobody can have answered yet.
fn limit_of(limits: &SupervisorConfig) -> u64 {
    u64::from(limits.stale_cycles).max(1)
}

fn watched(role: Role) -> Option<usize> {
    WATCHED.iter().position(|r| *r == role)
}

impl SupervisorStage {
    /// A supervisor with nothing seen yet.
    pub fn new(config: &Config) -> Self {
        Self {
            limits: config.supervisor.clone(),
            latch: Latch::default(),
            trip_seq: 0,
            prediction_seq: None,
            command_seq: None,
            run_start: 0,
            run_start_t_ns: 0,
            last_state: None,
            pending: None,
            commands: [None; 2],
            miss_streak: 0,
            operator_request_id: 0,
            operator_result: 0,
            operator_text: Text::default(),
            estop: false,
            silent_cycles: 0,
            lease_seq: 0,
            budgets: WATCHED.map(|r| config.budget_cycles(r).map_or(0, u64::from)),
            stale_since: [0; 3],
            late_us: [0; 3],
            stalls: [None; 3],
            reset_waiting: None,
            label: String::new(),
            arming: Arming::Armed,
            arm_cycles: u64::from(config.supervisor.arm_cycles),
            arm_wait: None,
            armed_seq: None,
            period_us: config.timing.sample_period_s * 1e6,
            streak_late_us: 0,
            streak_late_sum_us: 0,
            streak_explain_until: 0,
            answer_due: false,
        }
    }

    /// The same stage, arming as `supervisor.arm` says: torque only once
    /// every role has kept its deadlines for `arm_cycles` (and, with
    /// `on_reset`, after a reset). For a realtime stack; the in-process
    /// harness and lockstep have no deadlines to miss.
    pub fn arming(self) -> Self {
        let arming = match self.limits.arm {
            Arm::Auto => Arming::Arming { since: None },
            Arm::OnReset => Arming::AwaitingReset,
        };
        Self { arming, ..self }
    }

    /// Where the stage is in arming.
    pub fn arming_state(&self) -> Arming {
        self.arming
    }

    /// The cycle torque was last armed at (None: not yet).
    pub fn armed_seq(&self) -> Option<u64> {
        self.armed_seq
    }

    /// Whether the latched trip is explained by a measured stall beyond its
    /// budget: a silence or a miss streak whose stall is at least the
    /// budget less the staleness detection's slack (`stale_cycles`).
    pub fn explained(&self, trip: &Trip) -> bool {
        let Some(budget) = self.budget_cycles(trip) else { return false };
        let needed_us = budget.saturating_sub(u64::from(self.limits.stale_cycles)) as f64 * self.period_us;
        trip.stall_us().is_some_and(|us| us as f64 >= needed_us)
    }

    /// The budget a timing trip exceeded, ms (None: not a timing trip).
    pub fn budget_ms(&self, trip: &Trip) -> Option<f64> {
        self.budget_cycles(trip).map(|cycles| cycles as f64 * self.period_us / 1e3)
    }

    /// The budget a timing trip exceeded, cycles: the silent role's, or the
    /// miss streak's (None: not a timing trip).
    fn budget_cycles(&self, trip: &Trip) -> Option<u64> {
        match trip {
            Trip::Stale { role, .. } => watched(*role).map(|i| self.budgets[i]),
            Trip::MissStreak { .. } => Some(u64::from(self.limits.miss_streak_max)),
            _ => None,
        }
    }

    /// The supervisor of axis `name` of a robot: its trips and answers say so.
    pub fn for_axis(config: &Config, name: &str) -> Self {
        Self { label: format!("{name}: "), ..Self::new(config) }
    }

    /// Latch `trip` now (if the supervisor checks at all) and give the
    /// heartbeat `h` (this stage's newest) again with it: another axis of the
    /// robot tripped (`supervisor.trip_scope = "all"`).
    pub fn trip_with(&mut self, trip: Trip, h: &SafetyMsg) -> SafetyMsg {
        let mut out = self.heartbeat(h.seq, h.t_ns, Some(trip), h.stale_roles, h.flags & SAFETY_FLAG_DEGRADED != 0);
        out.silent_cycles = h.silent_cycles;
        out
    }

    /// The latched trip and the cycle it latched in.
    pub fn trip(&self) -> Option<(u64, Trip)> {
        self.latch.trip().map(|t| (self.trip_seq, t))
    }

    /// Whether the latched trip is this axis's own (not [`Trip::OtherAxis`]):
    /// the trip `supervisor.trip_scope = "all"` spreads to the other axes.
    pub fn tripped_on_its_own(&self) -> bool {
        self.trip().is_some_and(|(_, t)| !matches!(t, Trip::OtherAxis { .. }))
    }

    /// A stale spell that ended below its budget (no trip), once, as soon as
    /// the process has said how late it woke (or a status period has passed).
    pub fn take_stall(&mut self) -> Option<Stall> {
        let k = self.last_state.map_or(0, |s| s.seq);
        let i = self.stalls.iter().position(|s| s.is_some_and(|(st, until)| st.woke_late_us > 0 || k > until))?;
        self.stalls[i].take().map(|(st, _)| st)
    }

    /// Note `violation`, to be latched by the heartbeat of cycle `from` or
    /// later. The one due soonest is kept (one due later never holds back an
    /// e-stop or a violation of an earlier cycle; the latch keeps the first
    /// trip anyway).
    fn note(&mut self, from: u64, violation: Option<Trip>) {
        let Some(v) = violation else { return };
        if self.pending.is_none_or(|(due, _)| from < due) {
            self.pending = Some((from, v));
        }
    }

    /// The first cycle whose heartbeat latches a violation in a message of
    /// cycle `seq`: the next one, unless the message is [`Self::far_ahead`]:
    /// latched at once.
    fn due_after(&self, seq: u64) -> u64 {
        if self.far_ahead(seq) {
            0
        } else {
            seq + 1
        }
    }

    /// The pending violation the heartbeat of cycle `k` latches, if any.
    fn take_pending(&mut self, k: u64) -> Option<Trip> {
        let (from, trip) = self.pending?;
        (from <= k).then(|| {
            self.pending = None;
            trip
        })
    }

    /// The torque of the newest command before cycle `k` (0 before any), N m.
    fn command_before(&self, k: u64) -> f64 {
        self.commands.iter().flatten().find(|(seq, _)| *seq < k).map_or(0.0, |(_, u)| *u)
    }

    /// Whether a message of cycle `seq` is more than two cycles ahead of the
    /// newest state, which a message of this run cannot be in lockstep (a
    /// late one from before a drive-io restart, or one the supervisor is far
    /// behind on after a stall).
    fn far_ahead(&self, seq: u64) -> bool {
        self.last_state.is_some_and(|s| seq > s.seq + 2)
    }

    /// The newest seq seen from a process (`seen`) after its message of
    /// cycle `seq`, published at `t_ns`. A message of a run of drive-io
    /// before the current one (far ahead, and published before this run's
    /// first sample; far ahead alone is also a supervisor behind after a
    /// stall: it takes one state, then every message sent since) is no sign
    /// of life: its seq would hide a silence of the new run until the new run
    /// caught up with it.
    fn newest_seen(&self, seen: Option<u64>, seq: u64, t_ns: u64) -> Option<u64> {
        if self.far_ahead(seq) && t_ns < self.run_start_t_ns {
            return seen;
        }
        Some(seen.map_or(seq, |s| s.max(seq)))
    }

    /// A prediction arrived (the observer's sign of life; its values are
    /// checked for being finite, the compensation itself in the command).
    pub fn on_prediction(&mut self, p: &PredictionMsg) {
        self.prediction_seq = self.newest_seen(self.prediction_seq, p.seq, p.t_ns);
        if !p.is_finite() {
            self.note(self.due_after(p.seq), Some(Trip::NonFinite("disturbance prediction")));
        }
    }

    /// A command arrived.
    pub fn on_command(&mut self, c: &CommandMsg) {
        self.command_seq = self.newest_seen(self.command_seq, c.seq, c.t_ns);
        let finite = all_finite(&[c.u_nm, c.y_rad]) & all_finite(&c.f_des) & all_finite(&c.x_ref);
        let from = self.due_after(c.seq);
        if c.fault != 0 {
            self.note(from, Some(Trip::ControllerFault));
        } else if !finite {
            self.note(from, Some(Trip::NonFinite("torque command")));
        } else {
            let violation =
                check_torque(&self.limits, c.u_nm).or_else(|| check_disturbance(&self.limits, &c.torques()));
            self.note(from, violation);
        }
        // Only commands of this run that are not far ahead (see `due_after`) are kept for the torque check.
        if from > 0 && self.commands[0].is_none_or(|(seq, _)| c.seq > seq) {
            self.commands = [Some((c.seq, c.u_nm)), self.commands[0]];
        }
    }

    /// A process status arrived: how late it woke explains a silence.
    pub fn on_status(&mut self, s: &StatusMsg) {
        let Some(i) = Role::from_u32(s.role).and_then(watched) else { return };
        let late_us = s.worst_late_ns / 1000;
        if let Some((stall, _)) = &mut self.stalls[i] {
            stall.woke_late_us = stall.woke_late_us.max(late_us);
        }
        if let Some(w) = self.arm_wait.as_mut().filter(|w| w.role == WATCHED[i]) {
            w.woke_late_us = w.woke_late_us.max(late_us);
        }
        let streak_role = matches!(WATCHED[i], Role::DriveIo | Role::Controller);
        // The controller's late wakes add to drive-io's over a streak (drive-io's
        // own are counted cycle by cycle from its states).
        let controller_late = if WATCHED[i] == Role::Controller { late_us } else { 0 };
        if streak_role && self.miss_streak > 0 {
            self.streak_late_us = self.streak_late_us.max(late_us);
            self.streak_late_sum_us += controller_late;
        }
        if streak_role && matches!(self.latch.trip(), Some(Trip::MissStreak { .. })) {
            self.latch.explain_stall(WATCHED[i], late_us);
            if self.last_state.is_some_and(|st| st.seq <= self.streak_explain_until) {
                self.latch.add_streak_lateness(controller_late);
            }
        }
        let tripped = self.latch.trip().is_some_and(|t| t.silent_role() == Some(WATCHED[i]));
        if self.stale_since[i] > 0 || tripped {
            self.late_us[i] = self.late_us[i].max(late_us);
            self.latch.explain_stall(WATCHED[i], self.late_us[i]);
        }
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
        self.answer_due = true;
        match r.action {
            a if a == OperatorAction::EStop as u32 => {
                self.estop = true;
                self.note(0, Some(Trip::EStop));
                self.operator_result = OPERATOR_DONE;
                self.operator_text = Text::new(&format!("{}e-stop latched", self.label));
            }
            a if a == OperatorAction::Reset as u32 => {
                self.estop = false;
                let latched = self.latch.trip().is_some();
                match self.latch.reset(self.condition_now()) {
                    Ok(()) => {
                        self.pending = None;
                        self.operator_result = OPERATOR_DONE;
                        let text = self.rearm(latched);
                        self.operator_text = Text::new(&format!("{}reset: {text}", self.label));
                    }
                    Err(Trip::DriveFault { .. }) => {
                        // Answered once the drive has left Fault (or the wait is over).
                        let k = self.last_state.map_or(0, |s| s.seq);
                        self.reset_waiting = Some((r.request_id, k + DRIVE_RESET_WAIT_CYCLES));
                        self.operator_request_id = previous;
                    }
                    Err(t) => {
                        self.operator_result = OPERATOR_REFUSED;
                        self.operator_text = Text::new(&format!("{}reset refused: {t}", self.label));
                    }
                }
            }
            other => {
                self.operator_result = OPERATOR_REFUSED;
                self.operator_text = Text::new(&format!("{}unknown operator action {other}", self.label));
            }
        }
    }

    /// Age in cycles at cycle `k` of the newest message with seq `seen`, when
    /// the newest one expected then is of `expected`.
    fn age(&self, seen: Option<u64>, expected: u64) -> u64 {
        let last = seen.filter(|&s| s >= self.run_start).unwrap_or(self.run_start.saturating_sub(1));
        expected.saturating_sub(last)
    }

    /// Observer and controller ages at cycle k and what they mean: the trip
    /// (beyond a budget), the stale roles (beyond `stale_cycles`), degraded.
    fn stale_now(&self, k: u64) -> (Option<Trip>, u32, bool) {
        let limit = u64::from(self.limits.stale_cycles);
        let mut stale_roles = 0;
        let mut trip = None;
        let mut degraded = false;
        // A cycle's command comes after its state, the prediction of cycle k
        // after the state of k-1.
        let ages = [
            (Role::Controller, self.age(self.command_seq, k.saturating_sub(1))),
            (Role::Observer, self.age(self.prediction_seq, k)),
        ];
        for (role, age) in ages {
            let budget = self.budgets[watched(role).unwrap_or(0)];
            // The first cycles of a run: nobody can have answered yet.
            if k < self.run_start + limit_of(&self.limits) {
                continue;
            }
            if age > limit {
                stale_roles |= role.bit();
            }
            if age > budget {
                if role == Role::Observer && self.limits.observer_loss == ObserverLoss::Continue {
                    degraded = true;
                } else if trip.is_none() {
                    trip = Some(Trip::Stale { role, cycles: age, woke_late_us: 0 });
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
        if self.silent_cycles > self.budgets[0] {
            return Some(Trip::Stale { role: Role::DriveIo, cycles: self.silent_cycles, woke_late_us: 0 });
        }
        let state = self.last_state?;
        let u_nm = self.commands[0].map_or(0.0, |(_, u)| u);
        let inputs = Inputs { x: state.state(), u_nm };
        check(&self.limits, &inputs).or(drive_fault(&state)).or(self.stale_now(state.seq).0)
    }

    /// Track the stale spells of the watched roles at cycle `k` (bit set = stale now).
    fn track_stale(&mut self, k: u64, stale_roles: u32, ages: [u64; 3]) {
        for (i, role) in WATCHED.iter().enumerate() {
            if stale_roles & role.bit() != 0 {
                self.stale_since[i] = self.stale_since[i].max(ages[i]);
            } else if self.stale_since[i] > 0 {
                let tripped = self.latch.trip().is_some_and(|t| t.silent_role() == Some(*role));
                if !tripped {
                    let stall = Stall { role: *role, cycles: self.stale_since[i], woke_late_us: self.late_us[i] };
                    self.stalls[i] = Some((stall, k + STALL_REPORT_WAIT_CYCLES));
                }
                self.stale_since[i] = 0;
                self.late_us[i] = 0;
            }
        }
    }

    /// The heartbeat of cycle `state.seq`, stamped `t_ns`.
    pub fn on_state(&mut self, state: &StateMsg, t_ns: u64) -> SafetyMsg {
        let k = state.seq;
        if self.last_state.is_some_and(|s| k <= s.seq) {
            // drive-io restarted: a new run, the others re-seed and answer again.
            self.run_start = k;
            self.run_start_t_ns = state.t_ns;
            self.prediction_seq = None;
            self.command_seq = None;
            self.commands = [None; 2];
            // A violation of the old run is latched now, not at its old seq.
            if let Some((from, _)) = &mut self.pending {
                *from = 0;
            }
        } else if self.last_state.is_none() {
            self.run_start = k;
            self.run_start_t_ns = state.t_ns;
            if k > u64::from(self.limits.stale_cycles) {
                self.note(0, Some(Trip::StartedMidRun { seq: k }));
            }
        }
        let silence = self.silent_cycles;
        self.last_state = Some(*state);
        self.silent_cycles = 0;
        let missed = state.flags & STATE_FLAG_FALLBACK != 0;
        self.miss_streak = if missed { self.miss_streak + 1 } else { 0 };
        // How late drive-io woke for this cycle (its sample instant after its due time), µs.
        let late_us = state.t_ns.saturating_sub(state.due_ns) / 1000;
        self.streak_late_us = if missed { self.streak_late_us.max(late_us) } else { 0 };
        self.streak_late_sum_us = if missed { self.streak_late_sum_us + late_us } else { 0 };
        let inputs = Inputs { x: state.state(), u_nm: self.command_before(k) };
        let mut condition = self.take_pending(k);
        if !state.u_applied_nm.is_finite() {
            condition = condition.or(Some(Trip::NonFinite("applied torque")));
        }
        condition = condition.or(check(&self.limits, &inputs)).or(drive_fault(state));
        let (stale, stale_roles, degraded) = self.stale_now(k);
        condition = condition.or(stale);
        if self.miss_streak >= self.limits.miss_streak_max {
            let trip = Trip::MissStreak {
                count: self.miss_streak,
                woke_late_us: self.streak_late_us,
                late_total_us: self.streak_late_sum_us,
            };
            if self.latch.trip().is_none() {
                self.streak_explain_until = k + u64::from(self.limits.miss_streak_max);
            }
            condition = condition.or(Some(trip));
        }
        let ages = [silence, self.age(self.prediction_seq, k), self.age(self.command_seq, k.saturating_sub(1))];
        self.track_stale(k, stale_roles, ages);
        self.resolve_waiting_reset(k);
        // Deadlines kept this cycle, for arming: no role silent for more than
        // half its budget, drive-io not late by more than half its miss
        // streak's (a stall that long just after arming would leave less than
        // half a budget for the next one), no miss.
        let half_streak_us = f64::from(self.limits.miss_streak_max) * self.period_us / 2.0;
        let drive_late = late_us as f64 > half_streak_us;
        let long =
            (0..WATCHED.len()).find(|&i| ages[i] > self.budgets[i] / 2 && k >= self.run_start + limit_of(&self.limits));
        let wait = match (long, drive_late) {
            (Some(i), _) => Some(Stall { role: WATCHED[i], cycles: ages[i], woke_late_us: 0 }),
            (None, true) => Some(Stall { role: Role::DriveIo, cycles: 0, woke_late_us: late_us }),
            (None, false) => None,
        };
        let kept = wait.is_none() && !missed;
        let condition = self.arm(k, condition, kept, wait);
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
        self.answer_due = true;
        match refusal {
            None => {
                self.pending = None;
                self.operator_result = OPERATOR_DONE;
                let text = self.rearm(true);
                self.operator_text = Text::new(&format!("{}reset: {text} (the drive left Fault)", self.label));
            }
            Some(text) => {
                self.operator_result = OPERATOR_REFUSED;
                self.operator_text = Text::new(&format!("{}{text}", self.label));
            }
        }
    }

    /// drive-io published nothing for `cycles` cycles (by the wall clock):
    /// the heartbeat goes on, decided on the last state (its lease is not
    /// extended), flagging drive-io stale beyond `stale_cycles` and tripping
    /// beyond its budget.
    pub fn on_silence(&mut self, cycles: u64, t_ns: u64) -> SafetyMsg {
        let ended = self.last_state.is_some_and(|s| s.flags & STATE_FLAG_END != 0);
        // After drive-io's orderly stop its silence is no fault.
        let cycles = if ended { 0 } else { cycles };
        self.silent_cycles = cycles;
        let k = self.last_state.map_or(0, |s| s.seq);
        let condition = self.take_pending(u64::MAX).or_else(|| {
            (cycles > self.budgets[0]).then_some(Trip::Stale { role: Role::DriveIo, cycles, woke_late_us: 0 })
        });
        let stale = if cycles > u64::from(self.limits.stale_cycles) { Role::DriveIo.bit() } else { 0 };
        if stale != 0 {
            self.stale_since[0] = self.stale_since[0].max(cycles);
        }
        let long = cycles > self.budgets[0] / 2;
        let wait = Stall { role: Role::DriveIo, cycles, woke_late_us: 0 };
        let condition = self.arm(k, condition, !long, long.then_some(wait));
        let mut h = self.heartbeat(k, t_ns, condition, stale, false);
        h.silent_cycles = cycles.min(u64::from(u32::MAX)) as u32;
        h
    }

    /// Arming at cycle `k`: a timing condition (a silence, a miss streak)
    /// before torque was armed is not latched; it restarts the count, as
    /// does any cycle whose deadlines were not `kept` (`wait` says which
    /// role). Returns the condition to latch.
    fn arm(&mut self, k: u64, condition: Option<Trip>, kept: bool, wait: Option<Stall>) -> Option<Trip> {
        let Arming::Arming { since } = self.arming else {
            return match self.arming {
                Arming::AwaitingReset => condition.filter(|t| !t.is_timing()),
                _ => condition,
            };
        };
        let timing = condition.is_some_and(|t| t.is_timing());
        if timing || !kept {
            if let Some(w) = wait {
                let same = self.arm_wait.is_some_and(|a| a.role == w.role);
                let late = if same { self.arm_wait.map_or(0, |a| a.woke_late_us) } else { 0 };
                self.arm_wait = Some(Stall { woke_late_us: late.max(w.woke_late_us), ..w });
            }
            self.arming = Arming::Arming { since: Some(k + 1) };
            return condition.filter(|t| !t.is_timing());
        }
        let since = since.unwrap_or(k);
        self.arming = Arming::Arming { since: Some(since) };
        if condition.is_none() && self.latch.trip().is_none() && k + 1 >= since + self.arm_cycles {
            self.arming = Arming::Armed;
            self.armed_seq = Some(k);
            self.arm_wait = None;
        }
        condition
    }

    /// After a successful reset (of a trip, if `latched`): arm again (with
    /// arming on), and what the answer says. A reset with nothing latched
    /// while arming leaves the arming as it is.
    fn rearm(&mut self, latched: bool) -> String {
        let arming_on = self.arming != Arming::Armed || self.armed_seq.is_some();
        let start = arming_on && (latched || self.arming == Arming::AwaitingReset);
        if start {
            self.arming = Arming::Arming { since: None };
            self.arm_wait = None;
        }
        match self.arming {
            // Armed from the start (in process, lockstep), or armed and nothing to clear.
            Arming::Armed => "torque enabled".to_string(),
            _ if start => format!("arming: torque once every role has kept its deadlines for {:.0} ms", self.arm_ms()),
            _ => "nothing latched; arming goes on".to_string(),
        }
    }

    /// The arming time, ms.
    fn arm_ms(&self) -> f64 {
        self.arm_cycles as f64 * self.period_us / 1e3
    }

    /// What the heartbeat says while arming with nothing in the way.
    fn arm_hint(&self) -> String {
        match self.arming {
            Arming::AwaitingReset => "arming: waiting for `sea reset` (supervisor.arm = \"on_reset\")".to_string(),
            _ => format!("arming: torque once every role has kept its deadlines for {:.0} ms", self.arm_ms()),
        }
    }

    fn heartbeat(&mut self, k: u64, t_ns: u64, condition: Option<Trip>, stale_roles: u32, degraded: bool) -> SafetyMsg {
        let checking = self.limits.enabled || self.estop;
        let was = self.latch.trip();
        let trip = if checking { self.latch.update(condition) } else { self.latch.trip() };
        if was.is_none() && trip.is_some() {
            self.trip_seq = k;
        }
        let armed = self.arming == Arming::Armed;
        let enable = trip.is_none() && armed;
        if enable && self.silent_cycles == 0 {
            // Only a state extends the lease.
            self.lease_seq = k + u64::from(self.limits.lease_cycles);
        }
        let mut flags = 0;
        if degraded {
            flags |= SAFETY_FLAG_DEGRADED;
        }
        if self.estop {
            flags |= SAFETY_FLAG_ESTOP;
        }
        if trip.is_none() && !armed {
            flags |= SAFETY_FLAG_ARMING;
        }
        if trip.is_some_and(|t| self.explained(&t)) {
            flags |= SAFETY_FLAG_EXPLAINED;
        }
        let answer = std::mem::take(&mut self.answer_due) && trip.is_none();
        let text = match (trip, self.arm_wait) {
            _ if answer => self.operator_text,
            // A timing trip says the budget its stall is measured against.
            (Some(t), _) => match self.budget_ms(&t) {
                Some(b) => Text::new(&format!("{}{t} (budget {b:.1} ms)", self.label)),
                None => Text::new(&format!("{}{t}", self.label)),
            },
            (None, Some(w)) if !armed => Text::new(&format!("{}arming: {}, waiting", self.label, w.arming_text())),
            (None, None) if !armed && self.operator_request_id == 0 => {
                Text::new(&format!("{}{}", self.label, self.arm_hint()))
            }
            _ => self.operator_text,
        };
        SafetyMsg {
            seq: k,
            t_ns,
            enable: u32::from(enable),
            trip_code: trip.map_or(0, |t| u32::from(t.code())),
            trip_seq: if trip.is_some() { self.trip_seq } else { 0 },
            lease_seq: if enable { self.lease_seq } else { 0 },
            stale_roles,
            flags,
            operator_request_id: self.operator_request_id,
            operator_result: self.operator_result,
            silent_cycles: 0,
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

    /// The defaults with short limits (flagged stale after 3 cycles, every
    /// budget 6 cycles, a lease of 5), so the cycle numbers below are fixed.
    fn config_with(extra: &[&str]) -> Config {
        let mut sets: Vec<String> = [
            "supervisor.stale_cycles=3",
            "supervisor.lease_cycles=5",
            "supervisor.drive_io_budget_cycles=6",
            "drive.command_budget_cycles=6",
            "supervisor.observer_budget_cycles=6",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        sets.extend(extra.iter().map(|s| s.to_string()));
        Config::load(None, &sets).unwrap()
    }

    fn config() -> Config {
        config_with(&[])
    }

    fn state(seq: u64) -> StateMsg {
        StateMsg { seq, x: [0.01, 0.0, 0.0, 0.0], ..Default::default() }
    }

    /// The observer's prediction of cycle `seq + 1`, made after state `seq`.
    fn prediction_after(seq: u64) -> PredictionMsg {
        PredictionMsg { seq: seq + 1, flags: sea_core::msg::PREDICTION_FLAG_VALID, ..Default::default() }
    }

    fn command(seq: u64) -> CommandMsg {
        CommandMsg { seq, u_nm: 0.001, ..Default::default() }
    }

    fn reset(s: &mut SupervisorStage, id: u64) {
        s.on_operator(&OperatorMsg { request_id: id, action: OperatorAction::Reset as u32, ..Default::default() });
    }

    /// Run cycles `from..to` with the given processes answering.
    fn run(s: &mut SupervisorStage, from: u64, to: u64, observer: bool, controller: bool) -> SafetyMsg {
        let mut last = SafetyMsg::default();
        for k in from..to {
            last = s.on_state(&state(k), k);
            if observer {
                s.on_prediction(&prediction_after(k));
            }
            if controller {
                s.on_command(&command(k));
            }
        }
        last
    }

    #[test]
    fn a_command_latches_in_the_next_cycle_whether_it_came_before_or_after_that_state() {
        let c = config();
        let bad = |seq| CommandMsg { seq, u_nm: 2.0 * c.supervisor.torque_max_nm, ..Default::default() };
        // In order: state 10, its command (over the limit), state 11.
        let mut in_order = SupervisorStage::new(&c);
        run(&mut in_order, 0, 10, true, true);
        assert_eq!(in_order.on_state(&state(10), 10).enable, 1);
        in_order.on_prediction(&prediction_after(10));
        in_order.on_command(&bad(10));
        let h = in_order.on_state(&state(11), 11);
        assert_eq!((h.enable, h.trip_code), (0, 2), "the torque trip in the heartbeat of cycle 11");
        // The command of cycle 11 came before state 11 was looked at: it latches with state 12.
        let mut early = SupervisorStage::new(&c);
        run(&mut early, 0, 11, true, true);
        early.on_prediction(&prediction_after(11));
        early.on_command(&bad(11));
        let h = early.on_state(&state(11), 11);
        assert_eq!((h.enable, h.trip_code), (1, 0), "not yet at cycle 11: {}", h.text.as_string());
        let h = early.on_state(&state(12), 12);
        assert_eq!((h.enable, h.trip_code), (0, 2), "the torque trip in the heartbeat of cycle 12");
        assert_eq!(early.trip().map(|(k, _)| k), Some(12));
    }

    #[test]
    fn an_e_stop_is_not_held_back_by_a_violation_due_later() {
        let c = config();
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 11, true, true);
        // The prediction of cycle 12 is bad (latched with state 12), then the e-stop.
        s.on_prediction(&PredictionMsg { dis: [f64::NAN; 4], ..prediction_after(11) });
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::EStop as u32, ..Default::default() });
        let h = s.on_state(&state(11), 11);
        assert_eq!((h.enable, h.trip_code), (0, 9), "the e-stop in the next heartbeat: {}", h.text.as_string());
    }

    #[test]
    fn a_late_command_from_before_a_drive_io_restart_does_not_blind_the_new_run() {
        let c = config();
        let over = 2.0 * c.supervisor.torque_max_nm;
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 50, true, true);
        // drive-io restarts at 0; the old run's last command (cycle 49) comes at cycle 5.
        run(&mut s, 0, 5, true, true);
        s.on_command(&CommandMsg { seq: 49, u_nm: 0.001, ..Default::default() });
        run(&mut s, 5, 20, true, true);
        s.on_command(&CommandMsg { seq: 20, u_nm: over, ..Default::default() });
        let h = s.on_state(&state(21), 21);
        assert_eq!((h.enable, h.trip_code), (0, 2), "{}", h.text.as_string());
        // The new run's newest command is still over the limit: a reset is refused.
        reset(&mut s, 7);
        let h = s.on_state(&state(22), 22);
        assert_eq!(h.enable, 0, "{}", h.text.as_string());
        assert_eq!(h.operator_result, OPERATOR_REFUSED, "{}", h.text.as_string());
    }

    /// State `seq` sampled at `t_ns`.
    fn state_at(seq: u64, t_ns: u64) -> StateMsg {
        StateMsg { t_ns, ..state(seq) }
    }

    #[test]
    fn a_late_message_from_before_a_drive_io_restart_hides_no_silence_of_the_new_run() {
        let c = config();
        let (stale, budget) = (u64::from(c.supervisor.stale_cycles), u64::from(c.drive.command_budget_cycles));
        let mut s = SupervisorStage::new(&c);
        // The old run: cycles 0..500 sampled at 1000 + k ns.
        for k in 0..500 {
            s.on_state(&state_at(k, 1000 + k), k);
            s.on_prediction(&prediction_after(k));
            s.on_command(&command(k));
        }
        // drive-io restarts (first sample at 100 000 ns); the old run's last
        // command and prediction, published before that, come in cycle 2.
        for k in 0..3 {
            s.on_state(&state_at(k, 100_000 + k), k);
            s.on_prediction(&prediction_after(k));
            s.on_command(&command(k));
        }
        s.on_command(&CommandMsg { seq: 499, t_ns: 1499, ..command(499) });
        s.on_prediction(&PredictionMsg { t_ns: 1499, ..prediction_after(499) });
        // Then controller and observer fall silent: flagged after `stale`, tripped beyond the budget.
        let mut flagged = None;
        let mut tripped = None;
        for k in 3..3 + budget + 4 {
            let h = s.on_state(&state_at(k, 100_000 + k), k);
            if h.stale_roles != 0 && flagged.is_none() {
                flagged = Some((k, h.stale_roles));
            }
            if h.enable == 0 && tripped.is_none() {
                tripped = Some((k, h.trip_code));
            }
        }
        let both = Role::Controller.bit() | Role::Observer.bit();
        // The newest answers are the command of cycle 2 and the prediction of 3: ages k - 3.
        assert_eq!(flagged, Some((4 + stale, both)), "the old messages are no sign of life");
        assert_eq!(tripped, Some((4 + budget, 7)), "a silence beyond the budget trips");
    }

    #[test]
    fn a_supervisor_behind_counts_messages_ahead_of_it_as_signs_of_life() {
        let c = config();
        let budget = u64::from(c.drive.command_budget_cycles);
        let mut s = SupervisorStage::new(&c);
        for k in 0..20 {
            s.on_state(&state_at(k, 1000 + k), k);
            s.on_prediction(&prediction_after(k));
            s.on_command(&command(k));
        }
        // The supervisor stalls for more than the budget; the others ran on and
        // published (after the run's first sample) for cycles up to 20 + 2 budget.
        let ahead = 20 + 2 * budget;
        s.on_command(&CommandMsg { t_ns: 1000 + ahead, ..command(ahead) });
        s.on_prediction(&PredictionMsg { t_ns: 1000 + ahead, ..prediction_after(ahead) });
        // Now it takes the queued states one by one: nobody was silent.
        for k in 20..ahead {
            let h = s.on_state(&state_at(k, 1000 + k), k);
            assert_eq!((h.enable, h.stale_roles), (1, 0), "cycle {k}: {}", h.text.as_string());
        }
    }

    #[test]
    fn a_healthy_loop_is_enabled_every_cycle_with_a_lease() {
        let c = config();
        let mut s = SupervisorStage::new(&c);
        for k in 0..100 {
            let h = s.on_state(&state(k), k);
            assert_eq!((h.seq, h.enable, h.trip_code, h.stale_roles), (k, 1, 0, 0), "cycle {k}");
            assert_eq!(h.lease_seq, k + u64::from(c.supervisor.lease_cycles));
            s.on_prediction(&prediction_after(k));
            s.on_command(&command(k));
        }
    }

    #[test]
    fn a_silent_controller_is_flagged_then_trips_beyond_its_budget() {
        let c = config();
        let (stale, budget) = (u64::from(c.supervisor.stale_cycles), u64::from(c.drive.command_budget_cycles));
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 10, true, true);
        // The controller's last command is of cycle 9, the one expected at cycle k is
        // of k - 1: its age at cycle k is k - 10.
        let h = run(&mut s, 10, 11 + stale, true, false);
        assert_eq!((h.enable, h.stale_roles), (1, 0), "age {stale} is fresh");
        let h = run(&mut s, 11 + stale, 12 + stale, true, false);
        assert_eq!((h.enable, h.stale_roles), (1, Role::Controller.bit()), "flagged, not tripped");
        let h = run(&mut s, 12 + stale, 11 + budget, true, false);
        assert_eq!(h.enable, 1, "within the budget: no trip");
        let h = run(&mut s, 11 + budget, 12 + budget, true, false);
        assert_eq!((h.enable, h.trip_code, h.trip_seq), (0, 7, 11 + budget));
        assert_eq!(h.lease_seq, 0, "no lease while tripped");
        assert_eq!(
            h.text.as_string(),
            format!("controller silent for {} cycles (no stall reported: hung or dead) (budget 3.0 ms)", budget + 1)
        );
        // It comes back and says how late it woke: the trip says so; still latched until a reset.
        s.on_status(&StatusMsg { role: Role::Controller as u32, worst_late_ns: 4_200_000, ..Default::default() });
        let h = run(&mut s, 12 + budget, 20, true, true);
        assert_eq!(h.enable, 0);
        assert_eq!(
            h.text.as_string(),
            format!(
                "controller silent for {} cycles: it woke 4.2 ms late (stalled or stopped) (budget 3.0 ms)",
                budget + 1
            )
        );
        reset(&mut s, 1);
        let h = run(&mut s, 20, 21, true, true);
        assert_eq!((h.enable, h.operator_request_id, h.operator_result), (1, 1, OPERATOR_DONE));
    }

    #[test]
    fn a_stale_spell_within_the_budget_is_reported_once_with_its_lateness() {
        let c = config();
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 10, true, true);
        // The observer's newest prediction is of cycle 10: it is 4 cycles old at cycle 14.
        let h = run(&mut s, 10, 15, false, true);
        assert_eq!(h.stale_roles, Role::Observer.bit());
        // It catches up and says how late it woke.
        s.on_prediction(&prediction_after(14));
        s.on_status(&StatusMsg { role: Role::Observer as u32, worst_late_ns: 2_500_000, ..Default::default() });
        let h = run(&mut s, 15, 16, true, true);
        assert_eq!((h.enable, h.stale_roles), (1, 0));
        let stall = s.take_stall().expect("a stall was reported");
        assert_eq!((stall.role, stall.cycles, stall.woke_late_us), (Role::Observer, 4, 2500));
        assert_eq!(stall.to_string(), "observer was silent for 4 cycles: it woke 2.5 ms late");
        assert!(s.take_stall().is_none(), "once");
    }

    #[test]
    fn a_reset_is_refused_while_a_condition_holds() {
        let mut s = SupervisorStage::new(&config());
        run(&mut s, 0, 10, true, false);
        let h = run(&mut s, 10, 11, true, false);
        assert_eq!(h.trip_code, 7);
        reset(&mut s, 5);
        let h = run(&mut s, 11, 12, true, false);
        assert_eq!((h.enable, h.operator_result), (0, OPERATOR_REFUSED));
        assert!(h.text.as_string().starts_with("controller silent"), "{}", h.text.as_string());
        // The same request id again is ignored; a new one after recovery succeeds.
        run(&mut s, 12, 14, true, true);
        reset(&mut s, 6);
        assert_eq!(run(&mut s, 14, 15, true, true).enable, 1);
    }

    #[test]
    fn observer_loss_follows_the_policy() {
        for (policy, enable, degraded) in [("trip", 0, 0), ("continue", 1, SAFETY_FLAG_DEGRADED)] {
            let c = config_with(&[&format!("supervisor.observer_loss=\"{policy}\"")]);
            let mut s = SupervisorStage::new(&c);
            run(&mut s, 0, 10, true, true);
            let h = run(&mut s, 10, 20, false, true);
            assert_eq!((h.enable, h.flags & SAFETY_FLAG_DEGRADED), (enable, degraded), "{policy}");
            assert!(h.stale_roles & Role::Observer.bit() != 0);
        }
    }

    #[test]
    fn a_silent_drive_io_trips_beyond_its_budget_and_a_restarted_one_gets_a_grace() {
        let c = config();
        let budget = u64::from(c.supervisor.drive_io_budget_cycles);
        let mut s = SupervisorStage::new(&c);
        let h = run(&mut s, 0, 50, true, true);
        let lease = h.lease_seq;
        let h = s.on_silence(4, 0);
        assert_eq!((h.enable, h.seq, h.lease_seq, h.silent_cycles), (1, 49, lease, 4), "the lease is not extended");
        assert_eq!(h.stale_roles, Role::DriveIo.bit());
        assert_eq!(s.on_silence(budget, 0).enable, 1);
        let h = s.on_silence(budget + 1, 0);
        assert_eq!((h.enable, h.trip_code, h.seq), (0, 7, 49));
        assert!(h.text.as_string().starts_with("drive-io silent"));
        // drive-io restarts from seq 0; observer and controller answer again.
        let h = run(&mut s, 0, 10, true, true);
        assert_eq!((h.enable, h.stale_roles), (0, 0), "latched, nothing stale");
        reset(&mut s, 1);
        assert_eq!(run(&mut s, 10, 11, true, true).enable, 1);
    }

    #[test]
    fn nan_in_any_message_trips() {
        let c = config();
        type Poison = Box<dyn Fn(&mut SupervisorStage)>;
        let poison: [Poison; 5] = [
            Box::new(|s| s.on_prediction(&PredictionMsg { dis: [0.0, f64::NAN, 0.0, 0.0], ..prediction_after(5) })),
            Box::new(|s| s.on_command(&CommandMsg { u_nm: f64::NAN, ..command(5) })),
            Box::new(|s| s.on_command(&CommandMsg { x_ref: [0.0, f64::INFINITY, 0.0, 0.0], ..command(5) })),
            Box::new(|s| s.on_command(&CommandMsg { disturbance: [0.0, f64::NAN, 0.0, 0.0], ..command(5) })),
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
    fn an_implausible_compensation_trips() {
        let c = config();
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 6, true, true);
        s.on_command(&CommandMsg { disturbance: [0.0, 0.25, 0.0, 0.0], ..command(6) });
        let h = run(&mut s, 7, 8, true, true);
        assert_eq!((h.enable, h.trip_code), (0, 6), "{}", h.text.as_string());
    }

    #[test]
    fn a_supervisor_started_mid_run_waits_for_a_reset() {
        let mut s = SupervisorStage::new(&config());
        let h = run(&mut s, 1000, 1001, true, true);
        assert_eq!((h.enable, h.trip_code), (0, 11));
        reset(&mut s, 1);
        assert_eq!(run(&mut s, 1001, 1002, true, true).enable, 1);
    }

    #[test]
    fn estop_latches_and_reset_clears_it() {
        let mut s = SupervisorStage::new(&config());
        run(&mut s, 0, 5, true, true);
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::EStop as u32, ..Default::default() });
        let h = run(&mut s, 5, 6, true, true);
        assert_eq!((h.enable, h.trip_code, h.flags & SAFETY_FLAG_ESTOP), (0, 9, SAFETY_FLAG_ESTOP));
        reset(&mut s, 2);
        assert_eq!(run(&mut s, 6, 7, true, true).enable, 1);
    }

    #[test]
    fn a_drive_fault_trips_with_its_code_and_a_reset_waits_for_the_drive() {
        let mut s = SupervisorStage::new(&config());
        run(&mut s, 0, 5, true, true);
        let faulted = |k| StateMsg { flags: STATE_FLAG_DRIVE_FAULT, drive_error: 0x2310, ..state(k) };
        let cycle = |s: &mut SupervisorStage, st: StateMsg| {
            let h = s.on_state(&st, 0);
            s.on_prediction(&prediction_after(st.seq));
            s.on_command(&command(st.seq));
            h
        };
        let h = cycle(&mut s, faulted(5));
        assert_eq!((h.enable, h.trip_code), (0, 12));
        assert!(h.text.as_string().contains("0x2310"), "{}", h.text.as_string());
        // A reset while the drive still reports Fault waits (drive-io sends the
        // drive its fault-reset edge on the same request); no answer yet.
        reset(&mut s, 1);
        let h = cycle(&mut s, faulted(6));
        assert_eq!((h.enable, h.operator_request_id), (0, 0));
        // The drive leaves Fault: the same request enables torque.
        let h = cycle(&mut s, state(7));
        assert_eq!((h.enable, h.operator_request_id, h.operator_result), (1, 1, OPERATOR_DONE));
        // A drive that stays in Fault: the reset is refused after the wait.
        let mut k = 8;
        cycle(&mut s, faulted(k));
        reset(&mut s, 2);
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
            s.on_prediction(&prediction_after(k));
            s.on_command(&command(k));
        }
        assert_eq!((h.enable, h.trip_code), (0, 8));
        assert_eq!(h.flags & SAFETY_FLAG_EXPLAINED, 0, "no stall measured");
        assert!(h.text.as_string().contains("(no stall reported) (budget"), "{}", h.text.as_string());
    }

    #[test]
    fn a_streak_of_misses_after_a_late_wake_of_drive_io_is_explained_by_it() {
        let c = config();
        let mut s = SupervisorStage::new(&c);
        run(&mut s, 0, 5, true, true);
        let streak = u64::from(c.supervisor.miss_streak_max);
        let mut h = SafetyMsg::default();
        for k in 5..5 + streak {
            // drive-io woke 40 ms late for cycle 5 and catches up on the others.
            let late_ns = if k == 5 { 40_000_000 } else { 0 };
            let st =
                StateMsg { flags: STATE_FLAG_FALLBACK, t_ns: k * 500_000 + late_ns, due_ns: k * 500_000, ..state(k) };
            h = s.on_state(&st, 0);
            s.on_prediction(&prediction_after(k));
            s.on_command(&command(k));
        }
        assert_eq!((h.enable, h.trip_code), (0, 8));
        assert_ne!(h.flags & SAFETY_FLAG_EXPLAINED, 0, "a 40 ms stall is beyond the streak's budget");
        assert!(h.text.as_string().contains("a stall of 40.0 ms"), "{}", h.text.as_string());
    }

    #[test]
    fn a_streak_of_misses_on_a_throttled_host_is_explained_by_the_late_wakes_together() {
        let c = config();
        let streak = u64::from(c.supervisor.miss_streak_max);
        let budget_us = (streak - u64::from(c.supervisor.stale_cycles)) * 500;
        for (late_us, explained) in [(budget_us / streak + 10, true), (budget_us / streak / 2, false)] {
            let mut s = SupervisorStage::new(&c);
            run(&mut s, 0, 5, true, true);
            let mut h = SafetyMsg::default();
            for k in 5..5 + streak {
                // Late every cycle, by far less than the budget.
                let st = StateMsg {
                    flags: STATE_FLAG_FALLBACK,
                    t_ns: k * 500_000 + late_us * 1000,
                    due_ns: k * 500_000,
                    ..state(k)
                };
                h = s.on_state(&st, 0);
                s.on_prediction(&prediction_after(k));
                s.on_command(&command(k));
            }
            let text = h.text.as_string();
            assert_eq!((h.enable, h.trip_code), (0, 8), "{text}");
            assert_eq!(h.flags & SAFETY_FLAG_EXPLAINED != 0, explained, "late {late_us} us a cycle: {text}");
            assert!(text.contains("ms late in all, longest"), "{text}");
        }
    }

    #[test]
    fn the_controllers_late_wakes_over_a_streak_add_to_drive_ios() {
        let c = config();
        let streak = u64::from(c.supervisor.miss_streak_max);
        // drive-io 10 ms late in all; the controller reports a stall of 30 ms
        // during the streak, or (as a late report) just after it latched.
        for (during, after, explained) in [(30_000, 0, true), (0, 30_000, true), (0, 0, false)] {
            let mut s = SupervisorStage::new(&c);
            run(&mut s, 0, 5, true, true);
            let report = |s: &mut SupervisorStage, late_us: u64| {
                let worst_late_ns = late_us * 1000;
                s.on_status(&StatusMsg { role: Role::Controller as u32, worst_late_ns, ..Default::default() });
            };
            for k in 5..5 + streak {
                let late_ns = 10_000_000 / streak;
                let st = StateMsg {
                    flags: STATE_FLAG_FALLBACK,
                    t_ns: k * 500_000 + late_ns,
                    due_ns: k * 500_000,
                    ..state(k)
                };
                s.on_state(&st, 0);
                s.on_prediction(&prediction_after(k));
                s.on_command(&command(k));
                if k == 40 {
                    report(&mut s, during);
                }
            }
            report(&mut s, after);
            let k = 5 + streak;
            let h = s.on_state(
                &StateMsg { flags: STATE_FLAG_FALLBACK, t_ns: k * 500_000, due_ns: k * 500_000, ..state(k) },
                0,
            );
            let text = h.text.as_string();
            assert_eq!(h.trip_code, 8, "{text}");
            assert_eq!(h.flags & SAFETY_FLAG_EXPLAINED != 0, explained, "{during} {after}: {text}");
            if explained {
                assert!(text.contains("40.0 ms late in all, longest 30.0 ms (budget 40.0 ms)"), "{text}");
            }
        }
    }

    /// Arming on, 10 clean cycles to arm.
    fn arming_stage(extra: &[&str]) -> (Config, SupervisorStage) {
        let mut sets = vec!["supervisor.arm_cycles=10"];
        sets.extend_from_slice(extra);
        let c = config_with(&sets);
        let s = SupervisorStage::new(&c).arming();
        (c, s)
    }

    #[test]
    fn torque_waits_until_every_role_has_kept_its_deadlines_for_the_arming_time() {
        let (_, mut s) = arming_stage(&[]);
        let h = run(&mut s, 0, 9, true, true);
        assert_eq!((h.enable, h.trip_code, h.lease_seq), (0, 0, 0));
        assert_ne!(h.flags & SAFETY_FLAG_ARMING, 0);
        assert!(h.text.as_string().starts_with("arming: torque once"), "{}", h.text.as_string());
        let h = run(&mut s, 9, 10, true, true);
        assert_eq!((h.enable, h.flags & SAFETY_FLAG_ARMING, h.lease_seq), (1, 0, 9 + 5));
        assert_eq!((s.arming_state(), s.armed_seq()), (Arming::Armed, Some(9)));
    }

    #[test]
    fn a_stall_before_arming_delays_it_and_is_reported_not_latched() {
        let (c, mut s) = arming_stage(&[]);
        let budget = u64::from(c.supervisor.observer_budget_cycles);
        // The observer's first answer comes late: silent beyond its budget.
        let h = run(&mut s, 0, 12 + budget, false, true);
        assert_eq!((h.enable, h.trip_code), (0, 0), "no trip before arming");
        assert_eq!(h.text.as_string(), "arming: observer silent, waiting");
        s.on_status(&StatusMsg { role: Role::Observer as u32, worst_late_ns: 28_800_000, ..Default::default() });
        let h = run(&mut s, 12 + budget, 13 + budget, true, true);
        assert_eq!(h.text.as_string(), "arming: observer woke 28.8 ms late, waiting");
        assert_eq!(s.trip(), None);
        // Armed only after a clean run as long as the arming time.
        let back = 13 + budget;
        let h = run(&mut s, back, back + 9, true, true);
        assert_eq!(h.enable, 0);
        let h = run(&mut s, back + 9, back + 10, true, true);
        assert_eq!(h.enable, 1, "armed after 10 clean cycles");
        // Armed, the same stall trips as it always did.
        let k = back + 10;
        let h = run(&mut s, k, k + budget + 2, false, true);
        assert_eq!((h.enable, h.trip_code), (0, 7));
    }

    #[test]
    fn a_late_wake_of_drive_io_restarts_arming() {
        let (_, mut s) = arming_stage(&[]);
        run(&mut s, 0, 5, true, true);
        // Late by more than half the miss streak's budget (40 ms by default).
        let late = StateMsg { t_ns: 5_000_000 + 30_000_000, due_ns: 5_000_000, ..state(5) };
        let h = s.on_state(&late, 0);
        assert_eq!(h.text.as_string(), "arming: drive-io woke 30.0 ms late, waiting");
        s.on_prediction(&prediction_after(5));
        s.on_command(&command(5));
        let h = run(&mut s, 6, 15, true, true);
        assert_eq!(h.enable, 0, "9 clean cycles since");
        assert_eq!(run(&mut s, 15, 16, true, true).enable, 1);
    }

    #[test]
    fn arm_on_reset_waits_for_a_reset_then_arms() {
        let (_, mut s) = arming_stage(&["supervisor.arm=\"on_reset\""]);
        let h = run(&mut s, 0, 50, true, true);
        assert_eq!((h.enable, h.trip_code), (0, 0));
        assert!(h.text.as_string().contains("waiting for `sea reset`"), "{}", h.text.as_string());
        reset(&mut s, 1);
        let h = run(&mut s, 50, 51, true, true);
        assert_eq!((h.enable, h.operator_result), (0, OPERATOR_DONE));
        assert!(h.text.as_string().starts_with("reset: arming"), "{}", h.text.as_string());
        assert_eq!(run(&mut s, 51, 60, true, true).enable, 1);
    }

    #[test]
    fn a_reset_after_a_trip_arms_again() {
        let (_, mut s) = arming_stage(&[]);
        run(&mut s, 0, 20, true, true);
        s.on_operator(&OperatorMsg { request_id: 1, action: OperatorAction::EStop as u32, ..Default::default() });
        assert_eq!(run(&mut s, 20, 22, true, true).trip_code, 9);
        reset(&mut s, 2);
        let h = run(&mut s, 22, 23, true, true);
        assert_eq!((h.enable, h.trip_code, h.flags & SAFETY_FLAG_ARMING), (0, 0, SAFETY_FLAG_ARMING));
        assert_eq!(run(&mut s, 23, 40, true, true).enable, 1);
    }

    #[test]
    fn a_limit_violation_before_arming_latches_as_always() {
        let (c, mut s) = arming_stage(&[]);
        run(&mut s, 0, 3, true, true);
        let bad = StateMsg { x: [c.supervisor.deflection_max_rad * 2.0, 0.0, 0.0, 0.0], ..state(3) };
        let h = s.on_state(&bad, 0);
        assert_eq!((h.enable, h.trip_code), (0, 3));
        assert_eq!(h.flags & SAFETY_FLAG_ARMING, 0, "tripped, not arming");
    }
}
