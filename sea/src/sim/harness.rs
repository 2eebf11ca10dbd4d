//! The in-process closed loop: the same plant, observer and controller code
//! the processes run, called in the cycle order of docs/design/system.md section 2 with no IPC.
//!
//! Cycle k: the plant's sensors give x(k); the supervisor answers it with the
//! heartbeat of cycle k (having checked the prediction and command of k-1);
//! the controller completes the observer's prediction of cycle k with x(k)
//! and computes u(k) from it and F_des(t_k), then its horizon; the observer
//! takes x(k) and u(k) and predicts cycle k+1 (the split-phase DOb, as in
//! the processes); the plant integrates u(k) over [t_k, t_k+1) if the
//! heartbeat leases torque, else the safe state.

use controller::stage::ControllerStage;
use drive_io::stage::DriveStage;
use observer::stage::ObserverStage;
use sea_core::msg::{CommandMsg, HorizonMsg, ParamsMsg, PredictionMsg, ReferenceMsg, SafetyMsg, StateMsg};
use sea_core::scenario::Scenario;
use sea_core::Config;

/// One control sample of a run (all SI).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Time of the sample, s.
    pub t_s: f64,
    /// Desired spring torque, N m.
    pub f_des_nm: f64,
    /// True spring torque at t, N m.
    pub f_spring_nm: f64,
    /// Torque applied by the drive over [t, t+T), N m.
    pub u_nm: f64,
    /// Estimated collocated disturbance d1^, N m.
    pub d1_hat_nm: f64,
    /// Estimated link-side disturbance d2^, N m.
    pub d2_hat_nm: f64,
    /// Flat output y (dfdob) or measured link angle (baselines), rad.
    pub y_rad: f64,
    /// True motor angle, rad.
    pub q1_rad: f64,
    /// True link angle, rad.
    pub q2_rad: f64,
    /// True motor velocity, rad/s.
    pub dq1_rad_s: f64,
    /// True link velocity, rad/s.
    pub dq2_rad_s: f64,
    /// True contact torque of the environment on the link, N m.
    pub f_ext_nm: f64,
    /// Measured spring torque (nominal k times measured deflection), N m.
    pub f_meas_nm: f64,
    /// The controller's output was clipped at its limit.
    pub saturated: bool,
    /// The controller refused its input this cycle (zero torque was applied).
    pub fault: bool,
    /// The supervisor's latch is tripped (safe state: zero torque).
    pub tripped: bool,
    /// How drive-io ended the period (`STATE_FLAG_*`: horizon, safe state, ...);
    /// not part of trace.csv.
    pub period_flags: u32,
    /// Measured motor angle (the sensor's, what a real drive reports), rad; not part of trace.csv.
    pub q1_meas_rad: f64,
    /// Measured link angle, rad; not part of trace.csv.
    pub q2_meas_rad: f64,
}

/// The closed loop assembled from a validated config: the four process
/// stages (drive-io, supervisor, observer, controller) called in cycle order.
#[derive(Debug, Clone)]
pub struct Harness {
    config: Config,
    scenario: Scenario,
    drive: DriveStage,
    observer: ObserverStage,
    controller: ControllerStage,
    supervisor: supervisor::stage::SupervisorStage,
    /// The observer's prediction of the coming cycle.
    prediction: Option<PredictionMsg>,
    /// The controller's newest horizon (made only when drive-io will need it).
    horizon: HorizonMsg,
    /// The newest heartbeat drive-io received.
    heartbeat: Option<SafetyMsg>,
    /// Heartbeats on their way (delayed), with the cycle they arrive in, in sending order.
    in_flight: std::collections::VecDeque<(u64, SafetyMsg)>,
    drops: Drops,
    /// Torques on their way to the plant (a transport delay of as many cycles
    /// as it holds, [`Harness::set_command_delay`]), oldest first; empty: none.
    torque_delay: std::collections::VecDeque<f64>,
    /// Another axis's trip, latched in this cycle's heartbeat round
    /// (`supervisor.trip_scope = "all"`, [`Harness::spread_trip_at`]).
    spread: Option<(u64, supervisor::Trip)>,
    /// An application's references still to come, in the order they were
    /// sent, each offered to the controller at the first cycle at or after its `t_ns`.
    references: std::collections::VecDeque<ReferenceMsg>,
    /// Its references refused so far, and the first refusal's reason.
    refusals: (u64, Option<String>),
}

/// Messages the harness loses or delays on their way, by cycle: a stalled
/// or dead process seen from the others, in-process and deterministic. The
/// stages themselves run on (a stalled process catches up on its queued
/// inputs, and answers too late to count). A late command or prediction is
/// a lost one (drive-io and the controller use only those of their own
/// cycle), so only heartbeats have delays: drive-io runs on the newest
/// heartbeat it holds, whose lease may still cover the cycle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Drops {
    /// Commands (and their horizons) drive-io does not get.
    pub commands: Vec<std::ops::Range<u64>>,
    /// Predictions the controller does not get.
    pub predictions: Vec<std::ops::Range<u64>>,
    /// Heartbeats drive-io does not get.
    pub heartbeats: Vec<std::ops::Range<u64>>,
    /// Heartbeats of these cycles reach drive-io this many cycles late (a slow supervisor), in order.
    pub heartbeat_delays: Vec<(std::ops::Range<u64>, u64)>,
    /// Cycles the observer does not run at all (a stopped process: no
    /// prediction, and after it the gap in its states re-seeds it).
    pub observer_stalls: Vec<std::ops::Range<u64>>,
}

impl Drops {
    /// Lose the commands of these cycles.
    pub fn commands_in(cycles: std::ops::Range<u64>) -> Self {
        Self { commands: vec![cycles], ..Self::default() }
    }

    /// Lose the predictions of these cycles.
    pub fn predictions_in(cycles: std::ops::Range<u64>) -> Self {
        Self { predictions: vec![cycles], ..Self::default() }
    }

    /// Lose the heartbeats of these cycles.
    pub fn heartbeats_in(cycles: std::ops::Range<u64>) -> Self {
        Self { heartbeats: vec![cycles], ..Self::default() }
    }

    /// Stop the observer over these cycles.
    pub fn observer_stalled(cycles: std::ops::Range<u64>) -> Self {
        Self { observer_stalls: vec![cycles], ..Self::default() }
    }

    /// Deliver the heartbeats of these cycles `late` cycles late.
    pub fn heartbeats_late(cycles: std::ops::Range<u64>, late: u64) -> Self {
        Self { heartbeat_delays: vec![(cycles, late)], ..Self::default() }
    }

    /// How many cycles late the heartbeat of cycle `k` arrives.
    fn heartbeat_delay(&self, k: u64) -> u64 {
        self.heartbeat_delays.iter().find(|(r, _)| r.contains(&k)).map_or(0, |(_, late)| *late)
    }
}

fn dropped(ranges: &[std::ops::Range<u64>], k: u64) -> bool {
    ranges.iter().any(|r| r.contains(&k))
}

/// A model or design error while assembling the loop.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// The controller could not be designed.
    #[error("controller: {0}")]
    Controller(#[from] controller::stage::ApplyError),
    /// The observer could not be built.
    #[error("observer: {0}")]
    Observer(#[from] observer::ObserverError),
    /// A parameter request was refused (nothing changed).
    #[error("request refused: {0}")]
    Refused(String),
}

/// The trace row of one cycle from the messages the stages exchanged.
pub fn sample_of(
    state: &StateMsg,
    command: &CommandMsg,
    (applied_nm, period_flags): (f64, u32),
    model: &sea_core::NominalModel,
    tripped: bool,
    period_s: f64,
) -> Sample {
    let d = command.torques();
    Sample {
        t_s: state.seq as f64 * period_s,
        f_des_nm: command.f_des[0],
        f_spring_nm: state.truth[4],
        u_nm: applied_nm,
        d1_hat_nm: d.d1_nm,
        d2_hat_nm: d.d2_nm,
        y_rad: command.y_rad,
        q1_rad: state.truth[0],
        q2_rad: state.truth[2],
        dq1_rad_s: state.truth[1],
        dq2_rad_s: state.truth[3],
        f_ext_nm: state.truth[5],
        f_meas_nm: model.spring_torque_nm(&state.state()),
        saturated: command.saturated != 0,
        fault: command.fault != 0,
        tripped,
        period_flags,
        q1_meas_rad: state.x[0],
        q2_meas_rad: state.x[2],
    }
}

impl Harness {
    /// Assemble plant, observer and controller; everything starts at rest.
    pub fn new(config: &Config) -> Result<Self, HarnessError> {
        Self::with_supervisor(config, supervisor::stage::SupervisorStage::new(config))
    }

    /// The loop of axis `name` of a robot: its trips and answers say so.
    pub fn for_axis(config: &Config, name: &str) -> Result<Self, HarnessError> {
        Self::with_supervisor(config, supervisor::stage::SupervisorStage::for_axis(config, name))
    }

    fn with_supervisor(config: &Config, supervisor: supervisor::stage::SupervisorStage) -> Result<Self, HarnessError> {
        Ok(Self {
            config: config.clone(),
            scenario: Scenario::from_config(&config.scenario),
            drive: DriveStage::new(config),
            observer: ObserverStage::new(config)?,
            controller: ControllerStage::new(config)?,
            supervisor,
            prediction: None,
            horizon: HorizonMsg::default(),
            heartbeat: None,
            in_flight: std::collections::VecDeque::with_capacity(64),
            drops: Drops::default(),
            torque_delay: std::collections::VecDeque::new(),
            spread: None,
            references: std::collections::VecDeque::new(),
            refusals: (0, None),
        })
    }

    /// The run length the config asks for, s.
    pub fn duration_s(&self) -> f64 {
        match self.config.scenario.duration_s {
            d if d > 0.0 => d,
            _ => self.scenario.natural_duration_s(),
        }
    }

    /// Number of control samples in [`Harness::duration_s`].
    pub fn samples(&self) -> u64 {
        (self.duration_s() / self.config.timing.sample_period_s).round() as u64
    }

    /// The scenario being run.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Apply a parameter request between cycles, as the processes do.
    pub fn apply_params(&mut self, params: &ParamsMsg) -> Result<(), HarnessError> {
        self.observer.apply(params).map_err(|e| HarnessError::Refused(e.to_string()))?;
        self.controller.apply(params).map_err(|e| HarnessError::Refused(e.to_string()))?;
        Ok(())
    }

    /// An operator request (reset, e-stop) to the supervisor, answered in its next heartbeat.
    pub fn operator(&mut self, request: &sea_core::msg::OperatorMsg) {
        self.supervisor.on_operator(request);
    }

    /// Delay every command by `cycles` on its way to the plant (a pure
    /// transport delay: the plant applies u(k - cycles) in cycle k, zero before
    /// the first arrives), to find the delay that destabilises the loop.
    pub fn set_command_delay(&mut self, cycles: usize) {
        self.torque_delay = std::iter::repeat_n(0.0, cycles).collect();
    }

    /// Latch `trip` in the heartbeat round of cycle `seq` unless this axis
    /// has tripped by then: another axis of the robot tripped on its own in
    /// that round (`supervisor.trip_scope = "all"`, as the supervisor
    /// process spreads it).
    pub fn spread_trip_at(&mut self, seq: u64, trip: supervisor::Trip) {
        self.spread = Some((seq, trip));
    }

    /// The cycle of the latched trip if it is this axis's own (not another
    /// axis's, [`Self::spread_trip_at`]).
    pub fn own_trip_seq(&self) -> Option<u64> {
        self.supervisor.trip().filter(|_| self.supervisor.tripped_on_its_own()).map(|(seq, _)| seq)
    }

    /// Lose these messages from now on (see [`Drops`]). If the next command
    /// is now lost, the horizon of the last one is made now (the cycle made
    /// it only for a command it knew the next one of lost).
    pub fn set_drops(&mut self, drops: Drops) {
        let next = self.drive.seq();
        if let Some(last) = next.checked_sub(1) {
            let lost = |d: &Drops, k| dropped(&d.commands, k);
            if !lost(&self.drops, last) && !lost(&self.drops, next) && lost(&drops, next) {
                self.offer_horizon(last);
            }
        }
        self.drops = drops;
    }

    /// The controller's horizon after its command of cycle `k` (the last), to drive-io.
    fn offer_horizon(&mut self, k: u64) {
        self.controller.horizon(k, self.t_ns(k), &mut self.horizon);
        self.drive.offer_horizon(&self.horizon);
    }

    /// The time stamp of cycle `k`, ns.
    fn t_ns(&self, k: u64) -> u64 {
        k * self.config.timing.period_ns()
    }

    /// Stream `references` (sent at their `t_ns`, in order) to the
    /// controller as an application would, from the cycle each is due.
    pub fn stream_references(&mut self, references: &[ReferenceMsg]) {
        self.references.extend(references.iter().copied());
    }

    /// The streamed references refused so far, and the first refusal's reason.
    pub fn refusals(&self) -> (u64, Option<&str>) {
        (self.refusals.0, self.refusals.1.as_deref())
    }

    /// Run one cycle and return its sample.
    pub fn cycle(&mut self) -> Sample {
        let (state, safety, command) = self.exchange();
        let k = state.seq;
        if !dropped(&self.drops.heartbeats, k) {
            let at = k + self.drops.heartbeat_delay(k);
            if at <= k && self.in_flight.is_empty() {
                // Nothing on its way ahead of it: it arrives now.
                self.heartbeat = Some(safety);
            } else {
                self.in_flight.push_back((at, safety));
            }
        }
        // Messages arrive in the order they were sent: a late one holds back those after it.
        while self.in_flight.front().is_some_and(|(at, _)| *at <= k) {
            self.heartbeat = self.in_flight.pop_front().map(|(_, h)| h);
        }
        let u_nm = if self.torque_delay.is_empty() {
            command.u_nm
        } else {
            self.torque_delay.push_back(command.u_nm);
            self.torque_delay.pop_front().unwrap_or(0.0)
        };
        let delivered = (!dropped(&self.drops.commands, k)).then_some((u_nm, 0.0));
        let finish = self.drive.decide(delivered, self.heartbeat.as_ref()).unless_disabled(command.flags);
        let applied = self.drive.finish(finish);
        let tripped = safety.enable == 0;
        let period = self.config.timing.sample_period_s;
        let period_end = (applied.u_nm, self.drive.period_flags());
        sample_of(&state, &command, period_end, &self.config.nominal, tripped, period)
    }

    /// The messages of the current cycle (drive-io sample, heartbeat, command);
    /// the prediction of the next cycle is kept for it.
    fn exchange(&mut self) -> (StateMsg, SafetyMsg, CommandMsg) {
        let t_ns = self.t_ns(self.drive.seq());
        let state = self.drive.sample(t_ns, t_ns);
        let mut safety = self.supervisor.on_state(&state, t_ns);
        if let Some((_, trip)) = self.spread.filter(|(at, _)| *at == state.seq) {
            if self.supervisor.trip().is_none() {
                safety = self.supervisor.trip_with(trip, &safety);
            }
        }
        let observing = !dropped(&self.drops.observer_stalls, state.seq);
        if !observing {
            self.prediction = None;
        } else if let Some(seed) = self.observer.on_state(&state, t_ns) {
            self.prediction = Some(seed);
        }
        if let Some(p) = &self.prediction {
            self.supervisor.on_prediction(p);
        }
        let prediction = self.prediction.as_ref().filter(|_| !dropped(&self.drops.predictions, state.seq));
        while let Some(r) = self.references.front().filter(|r| r.t_ns <= t_ns).copied() {
            self.references.pop_front();
            if let Err(e) = self.controller.on_reference(&r, t_ns) {
                self.refusals.0 += 1;
                self.refusals.1.get_or_insert(e.to_string());
            }
        }
        let command = self.controller.on_inputs(&state, prediction, t_ns);
        self.supervisor.on_command(&command);
        // drive-io runs on a horizon only in a cycle whose command is lost,
        // and then on the newest one it got: the horizon of a delivered
        // command is made only when the next command is lost (in process a
        // command always comes at the start of its period, so the horizon's
        // provisional torque is never applied either). Making it every cycle
        // changes no trace; it was a third of the loop's time.
        let k = state.seq;
        if !dropped(&self.drops.commands, k) && dropped(&self.drops.commands, k + 1) {
            self.offer_horizon(k);
        }
        if observing {
            self.prediction = self.observer.predict(Some(&command), t_ns);
        }
        (state, safety, command)
    }

    /// The supervisor's latched trip and when it happened (s), if any.
    pub fn trip(&self) -> Option<(f64, supervisor::Trip)> {
        let period = self.config.timing.sample_period_s;
        self.supervisor.trip().map(|(seq, t)| (seq as f64 * period, t))
    }

    /// Run the whole configured duration and collect every sample.
    pub fn run(&mut self) -> Vec<Sample> {
        let n = self.samples();
        let mut out = Vec::with_capacity(n as usize);
        for _ in 0..n {
            out.push(self.cycle());
        }
        out
    }
}

/// Build and run a config; the common one-liner of experiments and tests.
pub fn simulate(config: &Config) -> Result<Vec<Sample>, HarnessError> {
    Ok(Harness::new(config)?.run())
}
