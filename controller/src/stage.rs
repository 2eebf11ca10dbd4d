//! One cycle of the controller, the same in the process and in the
//! in-process harness: complete the observer's prediction of cycle k with
//! x(k) (the split-phase DOb, `observer` crate docs), compute u(k) from
//! x(k), the estimate and F_des(k T), then the horizon of the next cycles
//! that drive-io runs on while commands are late.
//!
//! Every per-cycle decision about the disturbance compensation is here, as
//! one explicit [`ControllerMode`]:
//!
//! - `Normal`: the complete estimate of the cycle.
//! - `Extrapolating`: no valid prediction for the cycle (the observer is
//!   late or lost): the recent complete estimates are extrapolated
//!   ([`crate::extrapolate`]) for up to `controller.extrapolation_cycles`.
//! - `Degraded`: beyond the budget, a collocated deflection controller: the
//!   flat output is re-anchored on the measured link every cycle (the
//!   flatness model of a free link would otherwise wind y up against any
//!   contact), d2 is the quasi-static link balance `F_meas - b2 q2'` (what
//!   the link pushes against when it does not accelerate), the last d1^
//!   fades linearly to zero over `controller.observer_loss_fade_s`,
//!   derivatives are dropped.
//! - `BlendingBack`: estimates are back after a degraded spell: the
//!   compensation blends from the quasi-static value to them over the same
//!   fade time.
//! - `Reseeding`: drive-io has reported its safe state for more than
//!   [`RESEED_AFTER_SAFE_CYCLES`] cycles in a row (a shorter drop is ridden
//!   through): the controller re-seeds every cycle.
//!
//! Whenever it seeds after cycle 0 (torque back, a restart, a gap in the
//! states) its reference blends from the measured spring torque to the
//! scenario over `controller.resume_blend_s`: torque comes back without a kick.
//! After the safe state a built-in scenario also starts again from its
//! beginning: the link swung free while torque was off, and the first levels
//! bring it back to its load gently.
//! Commands without a complete estimate are flagged
//! [`COMMAND_FLAG_NO_ESTIMATE`]; an episode away from `Normal` is reported
//! once, when it ends ([`ControllerStage::take_episode`]).

use observer::{Completion, Observer, Prediction};
use sea_core::config::{ControllerKind, FeedbackState};
use sea_core::model::DisturbanceTorques;
use sea_core::msg::Role;
use sea_core::msg::{
    AckMsg, CommandMsg, ControllerMode, HorizonMsg, ParamsMsg, PredictionMsg, ReferenceMsg, SetpointMsg, StateMsg,
    COMMAND_FLAG_DISABLE, COMMAND_FLAG_NO_ESTIMATE, HORIZON_CAPACITY, SETPOINT_KEEP, SETPOINT_RELEASE, STATE_FLAG_SAFE,
};
use sea_core::request::{validate_params, validate_setpoint, RequestError};
use sea_core::{Config, Estimate, ForceRef, ModelError, NominalModel, State};

use crate::extrapolate::DisturbanceHistory;
use crate::reference::Reference;
use crate::stream::{Refusal, Stream};
use crate::{AnyController, ControlInput, ForceController};

/// Consecutive safe-state cycles after which the controller re-seeds.
pub const RESEED_AFTER_SAFE_CYCLES: u32 = 3;

/// Why a request was not applied.
#[derive(Debug, thiserror::Error)]
pub enum ApplyError {
    /// A value is out of range (nothing was changed).
    #[error(transparent)]
    Refused(#[from] RequestError),
    /// The gains could not be designed (nothing was changed).
    #[error(transparent)]
    Design(#[from] ModelError),
    /// The observer's split form could not be built for the bandwidth (nothing was changed).
    #[error(transparent)]
    Observer(#[from] observer::ObserverError),
}

/// A spell away from [`ControllerMode::Normal`], reported when it ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Episode {
    /// First cycle of the spell.
    pub from_seq: u64,
    /// Cycles on extrapolated estimates.
    pub extrapolated: u64,
    /// Cycles as a deflection controller.
    pub degraded: u64,
    /// Cycles blending back.
    pub blended: u64,
    /// Cycles whose prediction was there but invalid (the observer settling).
    pub invalid: u64,
}

impl std::fmt::Display for Episode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "from cycle {}: {} cycles without a complete estimate ({} extrapolated, {} as a deflection controller; \
             {} of them with an invalid prediction, the observer settling), then {} cycles blending back",
            self.from_seq,
            self.extrapolated + self.degraded,
            self.extrapolated,
            self.degraded,
            self.invalid,
            self.blended
        )
    }
}

/// The compensation's mode with the state that mode needs (one value: no
/// counters that mean something only in some modes). [`Phase::mode`] is
/// what the command reports.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// The complete estimate of the cycle.
    Normal,
    /// Estimates extrapolated from the recent complete ones.
    Extrapolating,
    /// A deflection controller, d1^ fading from its value at the loss.
    Degraded {
        /// The d1^ compensated when the estimates were lost, N m.
        d1_at_loss_nm: f64,
        /// Cycles degraded so far in this spell.
        cycles: u64,
    },
    /// Estimates back after a degraded spell: blending to them.
    BlendingBack {
        /// Cycles left of the blend.
        left: u64,
    },
    /// drive-io in its safe state: re-seeding every cycle (a blend under way goes on after it).
    Reseeding {
        /// Cycles left of a blend that was under way.
        blend_left: u64,
    },
}

impl Phase {
    /// The mode a command reports.
    fn mode(self) -> ControllerMode {
        match self {
            Phase::Normal => ControllerMode::Normal,
            Phase::Extrapolating => ControllerMode::Extrapolating,
            Phase::Degraded { .. } => ControllerMode::Degraded,
            Phase::BlendingBack { .. } => ControllerMode::BlendingBack,
            Phase::Reseeding { .. } => ControllerMode::Reseeding,
        }
    }
}

/// The split-phase completions the controller has built, by bandwidth (the
/// configured one and the latest requested, so a change never waits for a
/// discretisation on the critical path).
#[derive(Debug, Clone)]
struct Completions {
    config: Config,
    built: [Option<Completion>; 2],
}

impl Completions {
    fn new(config: &Config) -> Result<Self, observer::ObserverError> {
        let mut c = Self { config: config.clone(), built: [None, None] };
        c.prepare(config.observer.bandwidth_rad_s)?;
        Ok(c)
    }

    /// Build the completion of bandwidth `g` unless it is there.
    fn prepare(&mut self, g: f64) -> Result<(), observer::ObserverError> {
        if self.get(g).is_none() {
            let c = &self.config;
            let built = Observer::completion_at(&c.nominal, c.timing.sample_period_s, &c.observer, g)?;
            self.built.rotate_right(1);
            self.built[0] = Some(built);
        }
        Ok(())
    }

    fn get(&self, g: f64) -> Option<&Completion> {
        self.built.iter().flatten().find(|c| c.bandwidth_rad_s() == g)
    }
}

/// The references of the cycles ahead, each peeked once (the horizon asks
/// for the next `drive.command_budget_cycles` every cycle): a ring by cycle,
/// valid for one [`Reference::generation`].
#[derive(Debug, Clone)]
struct ReferencesAhead {
    generation: u64,
    /// Cycles `from..to` are in the ring.
    from: u64,
    to: u64,
    ring: [sea_core::ForceRef; HORIZON_CAPACITY],
}

impl ReferencesAhead {
    fn new() -> Self {
        Self { generation: u64::MAX, from: 0, to: 0, ring: [sea_core::ForceRef::default(); HORIZON_CAPACITY] }
    }

    /// The reference of cycles `first..first + len` (`len <= HORIZON_CAPACITY`), peeking only the new ones.
    fn update(&mut self, reference: &Reference, first: u64, len: usize) {
        let end = first + len as u64;
        if self.generation != reference.generation() || first < self.from || first > self.to {
            (self.generation, self.from, self.to) = (reference.generation(), first, first);
        }
        self.from = first;
        while self.to < end {
            self.ring[(self.to % HORIZON_CAPACITY as u64) as usize] = reference.peek(self.to);
            self.to += 1;
        }
    }

    /// The reference of cycle `seq` (within the last update).
    fn at(&self, seq: u64) -> sea_core::ForceRef {
        self.ring[(seq % HORIZON_CAPACITY as u64) as usize]
    }
}

/// The controller with its reference, seeding and degradation logic.
#[derive(Debug, Clone)]
pub struct ControllerStage {
    controller: AnyController,
    reference: Reference,
    config: Config,
    model: NominalModel,
    completions: Completions,
    seeded: bool,
    poles_rad_s: [f64; 4],
    design: sea_core::config::GainDesign,
    phase: Phase,
    /// The recent complete estimates.
    history: DisturbanceHistory,
    fade_cycles: u64,
    budget_cycles: u64,
    /// Consecutive cycles drive-io reported its safe state.
    safe_streak: u32,
    /// Torque comes back after the safe state: the scenario starts again from its beginning at the seed.
    restart_reference: bool,
    last_seq: Option<u64>,
    /// This cycle's compensation and state (for the horizon).
    last_disturbance: DisturbanceTorques,
    last_u_nm: f64,
    episode: Option<Episode>,
    ended: Option<Episode>,
    ahead: ReferencesAhead,
    /// An application's streamed reference (it drives the axis while engaged).
    stream: Stream,
    /// The first state's sample instant, ns: a reference from before it is of an old run.
    run_start_ns: Option<u64>,
    /// The reference and the measured state of the last cycle (a stream takes over from them).
    last_reference: ForceRef,
    last_x: State,
}

impl ControllerStage {
    /// An unseeded controller from the config.
    pub fn new(config: &Config) -> Result<Self, ApplyError> {
        let period = config.timing.sample_period_s;
        Ok(Self {
            controller: AnyController::from_config(config)?,
            reference: Reference::new(&config.scenario, period),
            config: config.clone(),
            model: config.nominal,
            completions: Completions::new(config)?,
            seeded: false,
            poles_rad_s: config.controller.poles_rad_s,
            design: config.controller.gain_design,
            phase: Phase::Normal,
            history: DisturbanceHistory::new(
                config.controller.extrapolation,
                config.controller.fit_window_cycles as usize,
                period,
            ),
            fade_cycles: (config.controller.observer_loss_fade_s / period).round() as u64,
            budget_cycles: u64::from(config.controller.extrapolation_cycles),
            safe_streak: 0,
            restart_reference: false,
            last_seq: None,
            last_disturbance: DisturbanceTorques::default(),
            last_u_nm: 0.0,
            episode: None,
            ended: None,
            ahead: ReferencesAhead::new(),
            stream: Stream::new(&config.reference, &config.supervisor, period),
            run_start_ns: None,
            last_reference: ForceRef::default(),
            last_x: State::default(),
        })
    }

    /// Offer an application's reference received at `now_ns`: taken, or
    /// refused with the reason (nothing applied).
    pub fn on_reference(&mut self, r: &ReferenceMsg, now_ns: u64) -> Result<(), Refusal> {
        let start = self.run_start_ns.unwrap_or(0);
        self.stream.offer(r, now_ns, start, self.last_reference, &self.last_x)
    }

    /// The axis's streamed reference: its owner, counts, silences and status.
    pub fn stream(&mut self) -> &mut Stream {
        &mut self.stream
    }

    /// Re-seed from the next state.
    pub fn reseed(&mut self) {
        self.seeded = false;
        self.history.clear();
    }

    /// The mode of the last cycle.
    pub fn mode(&self) -> ControllerMode {
        self.phase.mode()
    }

    /// The closed-loop poles in effect, rad/s.
    pub fn poles_rad_s(&self) -> [f64; 4] {
        self.poles_rad_s
    }

    /// The controller in effect (index into `ControllerKind::ALL`).
    pub fn controller_index(&self) -> u32 {
        ControllerKind::ALL.iter().position(|k| *k == self.config.controller.kind).unwrap_or(0) as u32
    }

    /// A spell away from normal operation that ended in the last cycle, once.
    pub fn take_episode(&mut self) -> Option<Episode> {
        self.ended.take()
    }

    /// Apply a parameter request between cycles, checked whole first: another
    /// controller (built from the config, seeded from the next state, its
    /// reference blended from the measured force), new closed-loop poles for
    /// the DF controller (the gain changes; the references stay continuous),
    /// the split form of a new DOb bandwidth made ready (the observer's
    /// predictions say from which cycle it applies). On error nothing changes.
    pub fn apply(&mut self, params: &ParamsMsg) -> Result<(), ApplyError> {
        validate_params(&self.config, params)?;
        self.completions.prepare(params.dob_bandwidth_rad_s)?;
        let kind = ControllerKind::ALL[params.controller as usize];
        if kind != self.config.controller.kind {
            let mut config = self.config.clone();
            config.controller.kind = kind;
            config.controller.poles_rad_s = self.poles_rad_s;
            self.controller = AnyController::from_config(&config)?;
            self.config = config;
            self.reseed();
        }
        if let AnyController::DfDob(c) = &mut self.controller {
            if params.poles_rad_s != self.poles_rad_s {
                c.set_poles(&params.poles_rad_s, self.design)?;
                self.poles_rad_s = params.poles_rad_s;
            }
        }
        Ok(())
    }

    /// Switch the force reference from cycle `seq` on (checked first).
    /// The operator's word is above an application's: a scenario or a
    /// constant force, or [`sea_core::msg::SETPOINT_TAKE_BACK`], takes the axis back from
    /// its application (blended from the streamed reference over
    /// `controller.resume_blend_s` at least) until [`SETPOINT_RELEASE`].
    pub fn set_reference(&mut self, setpoint: &SetpointMsg, seq: u64) -> Result<(), ApplyError> {
        validate_setpoint(&self.config, setpoint)?;
        let streamed = self.stream.engaged();
        match setpoint.scenario {
            SETPOINT_RELEASE => {
                self.stream.release();
                return Ok(());
            }
            SETPOINT_KEEP => {}
            _ => self.stream.take_back(),
        }
        // (A take-back leaves the scenario's reference as it is: `Reference::set` ignores it.)
        self.reference.set(setpoint, seq);
        if streamed && setpoint.scenario != SETPOINT_KEEP {
            let blend_s = setpoint.blend_s.max(self.config.controller.resume_blend_s);
            self.reference.resume_from(self.last_reference.f_nm, seq, blend_s, false);
        }
        Ok(())
    }

    /// Apply a parameter request that takes effect in cycle `seq` and answer
    /// it (stamped `t_ns`): accepted, or refused with the reason (nothing changed).
    pub fn on_params(&mut self, params: &ParamsMsg, seq: u64, t_ns: u64) -> AckMsg {
        let result = self.apply(params).map_err(|e| e.to_string());
        self.answer(params.request_id, seq, t_ns, result)
    }

    /// Apply a setpoint request from cycle `seq` on and answer it (stamped `t_ns`).
    pub fn on_setpoint(&mut self, setpoint: &SetpointMsg, seq: u64, t_ns: u64) -> AckMsg {
        let result = self.set_reference(setpoint, seq).map_err(|e| e.to_string());
        self.answer(setpoint.request_id, seq, t_ns, result)
    }

    fn answer(&self, id: u64, seq: u64, t_ns: u64, result: Result<(), String>) -> AckMsg {
        let mut ack = AckMsg::answer(Role::Controller, id, seq, t_ns, result);
        ack.poles_rad_s = self.poles_rad_s;
        ack.controller = self.controller_index();
        ack
    }

    /// The complete estimate of cycle `state.seq` from its prediction, if valid.
    fn complete(&mut self, state: &StateMsg, prediction: Option<&PredictionMsg>) -> Option<Estimate> {
        let p = prediction.filter(|p| p.seq == state.seq && p.is_finite())?;
        let estimate = p.estimate()?;
        if self.completions.get(p.bandwidth_rad_s).is_none() {
            // A bandwidth this controller was not told about (it restarted
            // after a change): built now, once.
            self.completions.prepare(p.bandwidth_rad_s).ok()?;
        }
        let c = self.completions.get(p.bandwidth_rad_s)?;
        let split = Prediction { estimate, x_ref: p.reference_state(), u_assumed_nm: p.u_assumed_nm };
        let e = c.estimate(&split, &state.state(), state.u_applied_nm);
        e.is_finite().then_some(e)
    }

    /// The disturbance to compensate in cycle `k` at measured state `x`, and the phase it puts the controller in.
    fn disturbance(&self, k: u64, fresh: Option<Estimate>, x: &State) -> (DisturbanceTorques, Phase) {
        let estimate = match fresh {
            Some(e) => Some((e.torques(&self.model), true)),
            None => self
                .history
                .newest_seq()
                .filter(|seen| k.saturating_sub(*seen) <= self.budget_cycles)
                .and_then(|_| self.history.at(k))
                .map(|d| (d, false)),
        };
        let d2_static = self.model.spring_torque_nm(x) - self.model.b2_nms_per_rad * x.dq2_rad_s;
        let fade = self.fade_cycles.max(1);
        let Some((d, fresh)) = estimate else {
            let (d1_at_loss_nm, cycles) = match self.phase {
                Phase::Degraded { d1_at_loss_nm, cycles } => (d1_at_loss_nm, cycles + 1),
                _ => (self.last_disturbance.d1_nm, 1),
            };
            let left = (1.0 - cycles as f64 / fade as f64).max(0.0);
            let d = DisturbanceTorques { d1_nm: d1_at_loss_nm * left, d2_nm: d2_static, ..Default::default() };
            return (d, Phase::Degraded { d1_at_loss_nm, cycles });
        };
        let blend_left = match self.phase {
            Phase::Degraded { .. } => self.fade_cycles,
            Phase::BlendingBack { left } | Phase::Reseeding { blend_left: left } => left,
            Phase::Normal | Phase::Extrapolating => 0,
        };
        if blend_left > 0 {
            let left = blend_left - 1;
            let w = 1.0 - left as f64 / fade as f64;
            let blended = DisturbanceTorques {
                d1_nm: w * d.d1_nm,
                d2_nm: w * d.d2_nm + (1.0 - w) * d2_static,
                d2_dot_nm_s: w * d.d2_dot_nm_s,
                d2_ddot_nm_s2: w * d.d2_ddot_nm_s2,
            };
            return (blended, Phase::BlendingBack { left });
        }
        (d, if fresh { Phase::Normal } else { Phase::Extrapolating })
    }

    /// Count the cycle into the current episode; close it when back to normal.
    fn note_episode(&mut self, k: u64, mode: ControllerMode, invalid: bool) {
        if mode == ControllerMode::Normal {
            self.ended = self.episode.take().or(self.ended);
            return;
        }
        if mode == ControllerMode::Reseeding && self.episode.is_none() {
            // drive-io in its safe state (start-up, a trip): the supervisor
            // reports that; nothing degraded on the controller's side.
            return;
        }
        let e =
            self.episode.get_or_insert(Episode { from_seq: k, extrapolated: 0, degraded: 0, blended: 0, invalid: 0 });
        match mode {
            ControllerMode::Extrapolating => e.extrapolated += 1,
            ControllerMode::Degraded => e.degraded += 1,
            ControllerMode::BlendingBack => e.blended += 1,
            ControllerMode::Normal | ControllerMode::Reseeding => {}
        }
        e.invalid += u64::from(invalid);
    }

    /// The command of cycle `state.seq`, stamped `t_ns`; `prediction` is used
    /// only if it is of the same cycle.
    pub fn on_inputs(&mut self, state: &StateMsg, prediction: Option<&PredictionMsg>, t_ns: u64) -> CommandMsg {
        let k = state.seq;
        if self.last_seq.is_some_and(|last| k != last + 1) {
            // A gap, or drive-io restarted: start again from the measured state.
            self.reseed();
        }
        self.last_seq = Some(k);
        self.run_start_ns.get_or_insert(state.t_ns);
        let x = state.state();
        self.safe_streak = if state.flags & STATE_FLAG_SAFE != 0 { self.safe_streak + 1 } else { 0 };
        let reseeding = self.safe_streak > RESEED_AFTER_SAFE_CYCLES;
        if reseeding {
            self.reseed();
            self.restart_reference = true;
        }
        if !self.seeded && x.is_finite() {
            self.controller.reset(&x);
            self.seeded = true;
            if k > 0 {
                let f = self.model.spring_torque_nm(&x);
                let restart = std::mem::take(&mut self.restart_reference);
                self.reference.resume_from(f, k, self.config.controller.resume_blend_s, restart);
                self.stream.resume_from(f);
            }
        }
        let scenario = self.reference.sample(k);
        let streamed = self.stream.sample(state.t_ns, &x, self.model.spring_torque_nm(&x));
        let reference = streamed.map_or(scenario, |s| s.reference);
        let disable = streamed.is_some_and(|s| s.disable);
        self.last_reference = reference;
        self.last_x = x;
        let fresh = self.complete(state, prediction);
        let invalid = fresh.is_none() && prediction.is_some_and(|p| p.seq == k && p.estimate().is_none());
        if let Some(e) = fresh {
            self.history.push(k, e.torques(&self.model));
        }
        let (d, phase) = self.disturbance(k, fresh, &x);
        if matches!(phase, Phase::Degraded { .. }) && x.is_finite() {
            self.controller.reset(&x);
        }
        let phase = match phase {
            _ if !reseeding => phase,
            Phase::BlendingBack { left } => Phase::Reseeding { blend_left: left },
            _ => Phase::Reseeding { blend_left: 0 },
        };
        let mode = phase.mode();
        self.note_episode(k, mode, invalid);
        self.phase = phase;
        self.last_disturbance = d;
        // The observer's state estimate where it makes one (the ESO), else the measured state.
        let estimated =
            fresh.and_then(|e| e.state).filter(|_| self.config.controller.feedback_state == FeedbackState::Estimate);
        let x_fb = estimated.map_or(x, |v| State::from_vector(&v));
        let out = self.controller.step(&ControlInput { x: x_fb, reference, disturbance: Some(d) });
        let (u_nm, y_rad, x_ref, saturated, fault) = match out {
            Ok(o) => (o.u_nm, o.y_rad, o.x_ref, o.saturated, false),
            Err(_) => (0.0, f64::NAN, [f64::NAN; 4], false, true),
        };
        self.last_u_nm = u_nm;
        CommandMsg {
            seq: k,
            t_ns,
            u_nm,
            y_rad,
            f_des: [reference.f_nm, reference.df_nm_s, reference.ddf_nm_s2],
            x_ref,
            disturbance: [d.d1_nm, d.d2_nm, d.d2_dot_nm_s, d.d2_ddot_nm_s2],
            saturated: u32::from(saturated),
            fault: u32::from(fault),
            flags: if fresh.is_some() { 0 } else { COMMAND_FLAG_NO_ESTIMATE }
                | if disable { COMMAND_FLAG_DISABLE } else { 0 },
            mode: mode as u32,
        }
    }

    /// The horizon after the command of cycle `seq` (the last
    /// [`Self::on_inputs`]), stamped `t_ns`, into `out`: for
    /// `drive.command_budget_cycles` cycles, the DF controller's deflection
    /// law ([`crate::DfDob::deflection_law`]: what it runs without estimates)
    /// with the scenario's force goal and d1^ as the controller would
    /// compensate it. A baseline holds its last command (gain 0).
    ///
    /// Why not continue the flat output with extrapolated estimates: the flat
    /// output integrates an extrapolation's error twice. Measured in-process
    /// (`tests/degradation.rs`), 24 cycles without commands on sine-5hz
    /// cost a worst force error of 0.43 mN m that way, 0.07 mN m on the
    /// deflection law (0.02 mN m without the outage).
    pub fn horizon(&mut self, seq: u64, t_ns: u64, out: &mut HorizonMsg) {
        let len = (self.config.drive.command_budget_cycles as usize).min(HORIZON_CAPACITY);
        out.seq = seq;
        out.t_ns = t_ns;
        out.len = len as u32;
        let estimating = matches!(self.phase, Phase::Normal | Phase::Extrapolating);
        let d1 = |i: usize| {
            let ahead = if estimating { self.history.at(seq + 1 + i as u64) } else { None };
            ahead.map_or(self.last_disturbance.d1_nm, |d| d.d1_nm)
        };
        match &self.controller {
            AnyController::DfDob(c) if self.seeded && self.last_u_nm.is_finite() => {
                // A streamed reference is not known ahead: its newest value is held.
                let held =
                    self.stream.engaged().then_some(ForceRef { f_nm: self.last_reference.f_nm, ..Default::default() });
                if held.is_none() {
                    self.ahead.update(&self.reference, seq + 1, len);
                }
                for i in 0..len {
                    let r = held.unwrap_or_else(|| self.ahead.at(seq + 1 + i as u64));
                    let (g, u_ff) = c.deflection_law(&r, d1(i));
                    out.gain = g;
                    out.u_ff_nm[i] = u_ff;
                    out.x_ref[i] = [0.0; 4];
                }
            }
            _ => {
                out.gain = [0.0; 4];
                out.u_ff_nm[..len].fill(if self.last_u_nm.is_finite() { self.last_u_nm } else { 0.0 });
                out.x_ref[..len].fill([0.0; 4]);
            }
        }
    }
}
