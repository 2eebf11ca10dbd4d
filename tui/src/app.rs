//! The dashboard's state, pure: messages go in, and what the panels show
//! comes out ([`crate::input`] turns key presses into [`Action`]s); nothing
//! here touches the terminal or the IPC.

use std::collections::VecDeque;

use sea_core::config::Robot;
use sea_core::config::{ControllerKind, ScenarioName};
use sea_core::msg::{
    AckMsg, Axes, CommandMsg, OperatorAction, ParamsMsg, PredictionMsg, Role, SafetyMsg, SetpointMsg, StateMsg,
    StatusMsg, StreamMsg, AXIS_ALL, OPERATOR_REFUSED, REPEAT_ON, SAFETY_FLAG_DEGRADED, SETPOINT_KEEP, SETPOINT_RELEASE,
    SETPOINT_TAKE_BACK,
};
use sea_core::Config;

/// Seconds of history the charts show.
pub const HISTORY_S: f64 = 4.0;
/// Keep every n-th cycle for the charts.
pub const DECIMATE: u64 = 4;
/// A process whose last status is older than this is shown dead, ns.
pub const ALIVE_NS: u64 = 1_000_000_000;
/// Lines kept in the event log.
pub const LOG_LINES: usize = 200;

/// What a key press asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Nothing to send.
    None,
    /// Leave the dashboard (the stack keeps running).
    Quit,
    /// Leave the dashboard and stop the whole stack (Ctrl-C, as in a terminal).
    StopStack,
    /// Send this parameter request (the full set).
    Params(ParamsMsg),
    /// Send this setpoint request.
    Setpoint(SetpointMsg),
    /// Send this operator request.
    Operator(OperatorAction),
}

/// What is being typed.
#[derive(Debug, Clone, PartialEq)]
pub enum Typing {
    /// A DOb bandwidth, rad/s.
    Bandwidth(String),
    /// Four poles, rad/s, comma-separated.
    Poles(String),
}

/// A request waiting for its answers.
#[derive(Debug, Clone, PartialEq)]
pub struct Pending {
    /// Request id.
    pub id: u64,
    /// What it asks, for humans.
    pub what: String,
    /// Who must answer.
    pub from: Vec<Role>,
    /// The axes that must answer (each of `from` for each).
    pub axes: Vec<u32>,
    /// Answers so far.
    pub answers: Vec<AckMsg>,
}

/// One chart series: (t s, value) points.
pub type Series = VecDeque<(f64, f64)>;

/// The recent history the charts draw.
#[derive(Debug, Clone, Default)]
pub struct History {
    /// F_des, N m.
    pub f_des: Series,
    /// Measured spring torque (nominal k times measured deflection), N m.
    pub f_meas: Series,
    /// d1^, N m.
    pub d1: Series,
    /// d2^, N m.
    pub d2: Series,
    /// Torque command u, N m.
    pub u: Series,
    /// Flat output y, rad.
    pub y: Series,
}

impl History {
    fn push(series: &mut Series, t: f64, v: f64) {
        if v.is_finite() {
            series.push_back((t, v));
        }
        while series.front().is_some_and(|(t0, _)| *t0 < t - HISTORY_S) {
            series.pop_front();
        }
    }

    fn clear(&mut self) {
        *self = Self::default();
    }
}

/// Per-process row of the table.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProcessRow {
    /// The newest status.
    pub status: Option<StatusMsg>,
    /// The one before (for the cycle rate).
    pub previous: Option<StatusMsg>,
}

impl ProcessRow {
    /// Alive: a status within [`ALIVE_NS`] of `now_ns`.
    pub fn alive(&self, now_ns: u64) -> bool {
        self.status.is_some_and(|s| now_ns.saturating_sub(s.t_ns) < ALIVE_NS)
    }

    /// Age of the newest status at `now_ns`, s (None: none yet).
    pub fn age_s(&self, now_ns: u64) -> Option<f64> {
        self.status.map(|s| now_ns.saturating_sub(s.t_ns) as f64 * 1e-9)
    }

    /// Cycles per second between the last two statuses.
    pub fn rate_hz(&self) -> Option<f64> {
        let (a, b) = (self.previous?, self.status?);
        let dt = b.t_ns.checked_sub(a.t_ns)? as f64 * 1e-9;
        (dt > 0.0 && b.pid == a.pid).then(|| b.cycles.saturating_sub(a.cycles) as f64 / dt)
    }
}

/// One axis in the all-axes table.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisRow {
    /// The axis's name.
    pub name: String,
    /// Its parameter set in effect (as acknowledged; from its config at start).
    pub params: ParamsMsg,
    /// The newest F_des, N m.
    pub f_des_nm: f64,
    /// The newest measured spring torque, N m.
    pub f_meas_nm: f64,
    /// The newest command, N m.
    pub u_nm: f64,
    /// The newest state's `STATE_FLAG_*` bits.
    pub state_flags: u32,
    /// The newest heartbeat.
    pub safety: Option<SafetyMsg>,
    /// What drives the axis, as the controller last said (None: nothing said yet).
    pub stream: Option<StreamMsg>,
    model: sea_core::NominalModel,
    last_trip: Option<u32>,
}

impl AxisRow {
    fn new(name: &str, config: &Config) -> Self {
        Self {
            name: name.into(),
            params: ParamsMsg::from_config(config),
            f_des_nm: f64::NAN,
            f_meas_nm: f64::NAN,
            u_nm: f64::NAN,
            state_flags: 0,
            safety: None,
            stream: None,
            model: config.nominal,
            last_trip: None,
        }
    }

    /// |F_des - F_meas| now, N m.
    pub fn force_error_nm(&self) -> f64 {
        (self.f_des_nm - self.f_meas_nm).abs()
    }
}

/// The whole dashboard state.
#[derive(Debug, Clone)]
pub struct App {
    /// Stack prefix.
    pub prefix: String,
    /// Sample period, s.
    pub period_s: f64,
    /// Largest bandwidth the observer accepts, rad/s.
    pub max_bandwidth_rad_s: f64,
    /// DOb bandwidth the estimates report, rad/s.
    pub bandwidth_in_effect_rad_s: Option<f64>,
    /// The selected scenario (index into `ScenarioName::ALL`).
    pub scenario: usize,
    /// The scenario restarts when it finishes (as last requested; from the config at start).
    pub repeat: bool,
    /// Rows in `Role` order: drive-io, observer, controller, supervisor.
    pub processes: [ProcessRow; 4],
    /// Chart data.
    pub history: History,
    /// What the bandwidth costs over the last 2 s (error, u noise, disturbance size).
    pub trade_off: crate::trade_off::TradeOff,
    /// The newest state's cycle.
    pub seq: u64,
    /// Text being typed, if any.
    pub typing: Option<Typing>,
    /// The help overlay is shown.
    pub help: bool,
    /// The request waiting for answers.
    pub pending: Option<Pending>,
    /// The last request's outcome (or a refused typed value), for the panel.
    pub outcome: Option<Result<String, String>>,
    /// Event log, newest last.
    pub log: VecDeque<String>,
    /// Monotonic now, ns (set by the caller each frame).
    pub now_ns: u64,
    /// Every axis (one for a plain config).
    pub axes: Vec<AxisRow>,
    /// The axis the charts, the safety panel and the parameter panel show (< `axes.len()`).
    selected: usize,
    /// Requests go to every axis (else to the selected one).
    pub all_axes: bool,
    last_alive: [bool; 4],
}

fn role_index(role: u32) -> Option<usize> {
    (1..=4).contains(&role).then(|| role as usize - 1)
}

impl App {
    /// A dashboard for stack `prefix` running `config` (one axis).
    pub fn new(prefix: &str, config: &Config) -> Self {
        Self::for_robot(prefix, &Robot::one(config.clone()))
    }

    /// A dashboard for stack `prefix` running every axis of `robot`.
    pub fn for_robot(prefix: &str, robot: &Robot) -> Self {
        let config = &robot.axes[0].config;
        let t = config.timing.sample_period_s;
        Self {
            prefix: prefix.into(),
            period_s: t,
            max_bandwidth_rad_s: config.observer.max_bandwidth_rad_s(t),
            bandwidth_in_effect_rad_s: None,
            scenario: ScenarioName::ALL.iter().position(|s| *s == config.scenario.name).unwrap_or(0),
            repeat: config.scenario.repeat,
            processes: [ProcessRow::default(); 4],
            history: History::default(),
            trade_off: crate::trade_off::TradeOff::new(t),
            seq: 0,
            typing: None,
            help: false,
            pending: None,
            outcome: None,
            log: VecDeque::new(),
            now_ns: 0,
            axes: robot.axes.iter().map(|a| AxisRow::new(&a.name, &a.config)).collect(),
            selected: 0,
            all_axes: false,
            last_alive: [false; 4],
        }
    }

    /// Show axis `i` (charts, safety, parameters); the charts start over.
    pub fn select(&mut self, i: usize) {
        if i >= self.axes.len() || i == self.selected {
            return;
        }
        self.selected = i;
        self.bandwidth_in_effect_rad_s = None;
        self.history.clear();
        self.trade_off.clear();
    }

    /// The axis shown.
    pub fn selected(&self) -> usize {
        self.selected
    }

    /// The row of the axis shown.
    pub fn shown(&self) -> &AxisRow {
        &self.axes[self.selected]
    }

    /// The parameter set in effect on the axis shown (as acknowledged; from its config at start).
    pub fn params(&self) -> &ParamsMsg {
        &self.shown().params
    }

    /// The newest heartbeat of the axis shown.
    pub fn safety(&self) -> Option<&SafetyMsg> {
        self.shown().safety.as_ref()
    }

    /// The axis a request goes to: the selected one, or [`AXIS_ALL`].
    pub fn target(&self) -> u32 {
        if self.all_axes {
            AXIS_ALL
        } else {
            self.selected as u32
        }
    }

    /// Every axis's states of a cycle: the table, and the selected axis's charts.
    pub fn on_states(&mut self, all: &Axes<StateMsg>) {
        for (row, s) in self.axes.iter_mut().zip(all.as_slice()) {
            row.f_meas_nm = row.model.spring_torque_nm(&s.state());
            row.state_flags = s.flags;
        }
        if let Some(s) = all.get(self.selected) {
            self.on_state(s);
        }
    }

    /// Every axis's predictions of a cycle.
    pub fn on_predictions(&mut self, all: &Axes<PredictionMsg>) {
        if let Some(p) = all.get(self.selected) {
            self.on_prediction(p);
        }
    }

    /// Every axis's commands of a cycle.
    pub fn on_commands(&mut self, all: &Axes<CommandMsg>) {
        for (row, c) in self.axes.iter_mut().zip(all.as_slice()) {
            row.f_des_nm = c.f_des[0];
            row.u_nm = c.u_nm;
        }
        if let Some(c) = all.get(self.selected) {
            self.on_command(c);
        }
    }

    /// Every axis's heartbeats of a cycle: each axis's trip is logged when it
    /// latches or clears; the selected axis's is shown; the operator's
    /// answer is the robot's (on every axis's heartbeat).
    pub fn on_safeties(&mut self, all: &Axes<SafetyMsg>) {
        let many = self.axes.len() > 1;
        let mut lines = Vec::new();
        for (row, h) in self.axes.iter_mut().zip(all.as_slice()) {
            let trip = (h.enable == 0).then_some(h.trip_code);
            if trip != row.last_trip {
                let name = if many { format!("{}: ", row.name) } else { String::new() };
                lines.push(match trip {
                    Some(_) => format!("TRIP at cycle {}: {}", h.trip_seq, h.text.as_string()),
                    None => format!("{name}torque enabled"),
                });
                row.last_trip = trip;
            }
            row.safety = Some(*h);
        }
        for l in lines {
            self.event(l);
        }
        if let Some(h) = all.get(self.selected) {
            self.answer_operator(h);
        }
    }

    /// Add a line to the event log.
    pub fn event(&mut self, line: impl Into<String>) {
        self.log.push_back(line.into());
        while self.log.len() > LOG_LINES {
            self.log.pop_front();
        }
    }

    fn t(&self, seq: u64) -> f64 {
        seq as f64 * self.period_s
    }

    /// A state arrived.
    pub fn on_state(&mut self, s: &StateMsg) {
        if s.seq < self.seq && self.seq - s.seq > 10 {
            self.history.clear();
            self.trade_off.clear();
            self.event(format!("drive-io restarted (cycle {})", s.seq));
        }
        self.seq = s.seq;
        let f_meas = self.shown().model.spring_torque_nm(&s.state());
        self.trade_off.on_state(s.seq, f_meas);
        if s.seq.is_multiple_of(DECIMATE) {
            let t = self.t(s.seq);
            History::push(&mut self.history.f_meas, t, f_meas);
        }
    }

    /// A prediction arrived (it carries the bandwidth in effect).
    pub fn on_prediction(&mut self, p: &PredictionMsg) {
        self.bandwidth_in_effect_rad_s = Some(p.bandwidth_rad_s);
    }

    /// A command arrived (with the disturbance it compensated).
    pub fn on_command(&mut self, c: &CommandMsg) {
        let d = c.torques();
        self.trade_off.on_command(c.seq, c.f_des[0], c.u_nm, d.d1_nm, d.d2_nm);
        if c.seq.is_multiple_of(DECIMATE) {
            let t = self.t(c.seq);
            let d = c.torques();
            History::push(&mut self.history.f_des, t, c.f_des[0]);
            History::push(&mut self.history.u, t, c.u_nm);
            History::push(&mut self.history.y, t, c.y_rad);
            History::push(&mut self.history.d1, t, d.d1_nm);
            History::push(&mut self.history.d2, t, d.d2_nm);
        }
    }

    /// A status arrived.
    pub fn on_status(&mut self, s: &StatusMsg) {
        if let Some(i) = role_index(s.role) {
            let row = &mut self.processes[i];
            row.previous = row.status;
            row.status = Some(*s);
        }
    }

    /// Log processes that appeared or vanished (call once per frame).
    pub fn check_liveness(&mut self) {
        for i in 0..4 {
            let alive = self.processes[i].alive(self.now_ns);
            if alive != self.last_alive[i] {
                let name = Role::ALL[i].name();
                self.event(if alive { format!("{name} up") } else { format!("{name} lost (no status for 1 s)") });
                self.last_alive[i] = alive;
            }
        }
    }

    /// A heartbeat of a one-axis stack arrived.
    pub fn on_safety(&mut self, h: &SafetyMsg) {
        self.on_safeties(&Axes::one(*h));
    }

    /// The pending operator request's answer, if `h` carries it.
    fn answer_operator(&mut self, h: &SafetyMsg) {
        if let Some(p) = &self.pending {
            if p.from.is_empty() && h.operator_request_id == p.id {
                let what = p.what.clone();
                self.outcome = Some(if h.operator_result == OPERATOR_REFUSED {
                    Err(format!("{what}: {}", h.text.as_string()))
                } else {
                    Ok(format!("{what}: done"))
                });
                self.event(match &self.outcome {
                    Some(Ok(m)) | Some(Err(m)) => m.clone(),
                    None => String::new(),
                });
                self.pending = None;
            }
        }
    }

    /// What drives an axis (the scenario or an application), from the controller.
    pub fn on_stream(&mut self, m: &StreamMsg) {
        if let Some(a) = self.axes.get_mut(m.axis as usize) {
            a.stream = Some(*m);
        }
    }

    /// An acknowledgement arrived.
    pub fn on_ack(&mut self, a: &AckMsg) {
        if let Some(row) = self.axes.get_mut(a.axis as usize).filter(|_| a.accepted == 1) {
            match Role::from_u32(a.role) {
                Some(Role::Observer) => row.params.dob_bandwidth_rad_s = a.dob_bandwidth_rad_s,
                Some(Role::Controller) => {
                    row.params.poles_rad_s = a.poles_rad_s;
                    row.params.controller = a.controller;
                }
                _ => {}
            }
        }
        let Some(p) = self.pending.as_mut() else { return };
        if a.request_id != p.id || p.answers.iter().any(|o| o.role == a.role && o.axis == a.axis) {
            return;
        }
        p.answers.push(*a);
        let answered = |r: Role, axis: u32| p.answers.iter().any(|o| o.role == r as u32 && o.axis == axis);
        if !p.from.iter().all(|r| p.axes.iter().all(|x| answered(*r, *x))) {
            return;
        }
        let many = self.axes.len() > 1;
        let names: Vec<String> = self.axes.iter().map(|r| r.name.clone()).collect();
        let what = p.what.clone();
        let refused: Vec<String> = p
            .answers
            .iter()
            .filter(|o| o.accepted == 0)
            .map(|o| {
                let who = Role::from_u32(o.role).map_or("?", Role::name);
                match names.get(o.axis as usize).filter(|_| many) {
                    Some(axis) => format!("{axis} {who}: {}", o.text.as_string()),
                    None => format!("{who}: {}", o.text.as_string()),
                }
            })
            .collect();
        let seq = p.answers.iter().map(|o| o.seq).max().unwrap_or(0);
        self.outcome = Some(if refused.is_empty() {
            Ok(format!("{what}: applied at cycle {seq}"))
        } else {
            Err(format!("{what} refused: {}", refused.join("; ")))
        });
        let line = match &self.outcome {
            Some(Ok(m)) | Some(Err(m)) => m.clone(),
            None => String::new(),
        };
        self.event(line);
        self.pending = None;
    }

    /// The request `action` went out with id `id`.
    pub fn sent(&mut self, id: u64, action: &Action) {
        let (what, from) = match action {
            Action::Params(p) => (self.describe_params(p), vec![Role::Observer, Role::Controller]),
            Action::Setpoint(s) => (describe_setpoint(s), vec![Role::Controller]),
            Action::Operator(a) => (format!("{a:?}"), Vec::new()),
            Action::None | Action::Quit | Action::StopStack => return,
        };
        let target = match action {
            Action::Params(p) => p.axis,
            Action::Setpoint(s) => s.axis,
            _ => AXIS_ALL,
        };
        let axes: Vec<u32> = if target == AXIS_ALL { (0..self.axes.len() as u32).collect() } else { vec![target] };
        let what = match (self.axes.len() > 1, target) {
            (false, _) => what,
            (true, AXIS_ALL) => format!("{what} (all axes)"),
            (true, t) => format!("{what} ({})", self.axes.get(t as usize).map_or("?", |r| r.name.as_str())),
        };
        self.event(format!("sent: {what}"));
        self.outcome = None;
        self.pending = Some(Pending { id, what, from, axes, answers: Vec::new() });
    }

    fn describe_params(&self, p: &ParamsMsg) -> String {
        let mut parts = Vec::new();
        if p.dob_bandwidth_rad_s != self.params().dob_bandwidth_rad_s {
            parts.push(format!("g = {:.0} rad/s", p.dob_bandwidth_rad_s));
        }
        if p.poles_rad_s != self.params().poles_rad_s {
            parts.push(format!("poles {:?}", p.poles_rad_s));
        }
        if p.controller != self.params().controller {
            parts.push(format!("controller {}", controller_name(p.controller)));
        }
        if parts.is_empty() {
            "parameters (unchanged)".into()
        } else {
            parts.join(", ")
        }
    }

    /// Whether the force loop runs with torque enabled.
    pub fn enabled(&self) -> bool {
        self.safety().is_some_and(|h| h.enable == 1)
    }

    /// Degraded operation (observer lost, policy continue).
    pub fn degraded(&self) -> bool {
        self.safety().is_some_and(|h| h.flags & SAFETY_FLAG_DEGRADED != 0)
    }
}

/// The name of controller index `i`.
pub fn controller_name(i: u32) -> &'static str {
    ControllerKind::ALL.get(i as usize).map_or("?", |k| k.name())
}

fn describe_setpoint(s: &SetpointMsg) -> String {
    match (s.scenario, ScenarioName::ALL.get(s.scenario as usize)) {
        (SETPOINT_KEEP, _) => format!("repeat {}", if s.repeat == REPEAT_ON { "on" } else { "off" }),
        (SETPOINT_TAKE_BACK, _) => "axis taken back from its application".into(),
        (SETPOINT_RELEASE, _) => "axis given back to applications".into(),
        (_, Some(n)) => format!("scenario {}", n.name()),
        (_, None) => format!("constant {:.2} mN m", s.f_nm * 1e3),
    }
}

#[cfg(test)]
mod robot_tests {
    use super::*;
    use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
    use sea_core::msg::{Text, STATE_FLAG_SAFE};

    fn key(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    fn robot() -> App {
        let text = "[[axis]]\nname = \"hip\"\n[[axis]]\nname = \"knee\"\n[axis.observer]\nbandwidth_rad_s = 700.0\n";
        App::for_robot("t", &Robot::load(Some(text), &[]).unwrap())
    }

    fn ack(id: u64, role: Role, axis: u32) -> AckMsg {
        AckMsg {
            request_id: id,
            role: role as u32,
            axis,
            accepted: 1,
            dob_bandwidth_rad_s: 800.0,
            ..Default::default()
        }
    }

    #[test]
    fn tab_shows_another_axis_and_requests_name_it_or_every_axis() {
        let mut a = robot();
        assert_eq!(a.axes.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(), ["hip", "knee"]);
        assert_eq!(a.on_key(key(KeyCode::Tab)), Action::None);
        assert_eq!(a.selected(), 1);
        assert_eq!(a.params().dob_bandwidth_rad_s, 700.0, "the knee's own parameters");
        let Action::Params(p) = a.on_key(key(KeyCode::Up)) else { panic!("params") };
        assert_eq!(p.axis, 1, "to the shown axis");
        let Action::Setpoint(s) = a.on_key(key(KeyCode::Char('s'))) else { panic!("setpoint") };
        assert_eq!(s.axis, 1);
        a.on_key(key(KeyCode::Char('a')));
        let Action::Params(p) = a.on_key(key(KeyCode::Up)) else { panic!("params") };
        assert_eq!(p.axis, AXIS_ALL, "to every axis");
        // Pending until both roles of both axes have answered.
        a.sent(7, &Action::Params(p));
        for (role, axis) in [(Role::Observer, 0), (Role::Controller, 0), (Role::Observer, 1)] {
            a.on_ack(&ack(7, role, axis));
            assert!(a.pending.is_some(), "{role:?} of axis {axis} is not all");
        }
        a.on_ack(&ack(7, Role::Controller, 1));
        assert!(a.pending.is_none() && matches!(&a.outcome, Some(Ok(m)) if m.contains("all axes")), "{:?}", a.outcome);
        assert_eq!((a.axes[0].params.dob_bandwidth_rad_s, a.params().dob_bandwidth_rad_s), (800.0, 800.0));
        assert_eq!(a.on_key(KeyEvent::new(KeyCode::BackTab, KeyModifiers::SHIFT)), Action::None);
        assert_eq!(a.selected(), 0);
    }

    #[test]
    fn the_table_follows_every_axis_and_a_trip_is_logged_with_its_axis() {
        let mut a = robot();
        let mut states = Axes::<StateMsg>::new(2);
        states.axes[1].x = [0.01, 0.0, 0.0, 0.0];
        states.axes[1].flags = STATE_FLAG_SAFE;
        a.on_states(&states);
        let mut commands = Axes::<CommandMsg>::new(2);
        commands.axes[1].f_des = [0.007, 0.0, 0.0];
        commands.axes[1].u_nm = 0.002;
        a.on_commands(&commands);
        let knee = &a.axes[1];
        assert!(knee.f_meas_nm > 0.0 && knee.force_error_nm() > 0.0 && knee.u_nm == 0.002);
        assert!(knee.state_flags & STATE_FLAG_SAFE != 0);
        assert!(a.history.u.iter().all(|(_, u)| *u == 0.0), "the charts are the hip's");
        let mut beats = Axes::<SafetyMsg>::new(2);
        beats.axes[0].enable = 1;
        beats.axes[1] =
            SafetyMsg { trip_code: 2, trip_seq: 9, text: Text::new("knee: torque command"), ..Default::default() };
        a.on_safeties(&beats);
        assert!(a.log.iter().any(|l| l == "TRIP at cycle 9: knee: torque command"), "{:?}", a.log);
        assert!(a.enabled(), "the shown axis (the hip) is enabled");
        a.select(1);
        assert!(!a.enabled());
    }
}
