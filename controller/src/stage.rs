//! One cycle of the controller process, the same in the process and in the
//! in-process harness: seed on the first state, compute u(k) from x(k), the
//! estimate and F_des(k T).
//!
//! Without an estimate of its cycle (the observer is late or lost) the last
//! estimate is held for `controller.estimate_hold_cycles` cycles (a late
//! estimate on a busy machine changes nothing else); after that the
//! controller degrades to a collocated deflection controller: the flat output
//! is re-anchored on the measured link every such cycle (the flatness model
//! of a free link would otherwise wind y up against any contact), d2 is taken
//! as the quasi-static link balance `F_meas - b2 q2'` (the measured spring
//! torque: what the link pushes against when it does not accelerate), the
//! last d1^ fades linearly to zero over `controller.observer_loss_fade_s`,
//! derivatives are dropped, and the command is flagged
//! [`COMMAND_FLAG_NO_ESTIMATE`]. When estimates come back, the compensation
//! blends from that quasi-static value to them over the same fade time.
//!
//! While drive-io reports its safe state for more than
//! [`RESEED_AFTER_SAFE_CYCLES`] cycles in a row the controller re-seeds every
//! cycle (a shorter drop, e.g. one late heartbeat, is ridden through), and
//! whenever it seeds after cycle 0 (torque back, a restart, a gap)
//! its reference blends from the measured spring torque to the scenario over
//! `controller.resume_blend_s`: torque comes back without a kick.

use sea_core::config::ControllerKind;
use sea_core::model::DisturbanceTorques;
use sea_core::msg::{
    CommandMsg, EstimateMsg, ParamsMsg, SetpointMsg, StateMsg, COMMAND_FLAG_NO_ESTIMATE, STATE_FLAG_SAFE,
};
use sea_core::request::{validate_params, validate_setpoint, RequestError};
use sea_core::{Config, ModelError, NominalModel, State};

use crate::reference::Reference;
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
}

/// The controller with its reference and seeding logic.
#[derive(Debug, Clone)]
pub struct ControllerStage {
    controller: AnyController,
    reference: Reference,
    config: Config,
    model: NominalModel,
    seeded: bool,
    poles_rad_s: [f64; 4],
    design: sea_core::config::GainDesign,
    last_disturbance: Option<DisturbanceTorques>,
    cycles_without_estimate: u64,
    fade_cycles: u64,
    /// Cycles left of the blend back to the estimates.
    blend_back: u64,
    /// Cycles the last estimate is held before degrading.
    hold_cycles: u64,
    /// Running as a deflection controller (no estimate beyond the hold).
    degraded: bool,
    /// Consecutive cycles drive-io reported its safe state.
    safe_streak: u32,
}

impl ControllerStage {
    /// An unseeded controller from the config.
    pub fn new(config: &Config) -> Result<Self, ModelError> {
        let period = config.timing.sample_period_s;
        Ok(Self {
            controller: AnyController::from_config(config)?,
            reference: Reference::new(&config.scenario, period),
            config: config.clone(),
            model: config.nominal,
            seeded: false,
            poles_rad_s: config.controller.poles_rad_s,
            design: config.controller.gain_design,
            last_disturbance: None,
            cycles_without_estimate: 0,
            fade_cycles: (config.controller.observer_loss_fade_s / period).round() as u64,
            blend_back: 0,
            hold_cycles: u64::from(config.controller.estimate_hold_cycles),
            degraded: false,
            safe_streak: 0,
        })
    }

    /// Re-seed from the next state.
    pub fn reseed(&mut self) {
        self.seeded = false;
        self.last_disturbance = None;
    }

    /// Cycles without a fresh estimate so far (0: the last one had one).
    pub fn cycles_without_estimate(&self) -> u64 {
        self.cycles_without_estimate
    }

    /// The closed-loop poles in effect, rad/s.
    pub fn poles_rad_s(&self) -> [f64; 4] {
        self.poles_rad_s
    }

    /// The controller in effect (index into `ControllerKind::ALL`).
    pub fn controller_index(&self) -> u32 {
        ControllerKind::ALL.iter().position(|k| *k == self.config.controller.kind).unwrap_or(0) as u32
    }

    /// Apply a parameter request between cycles, checked whole first: another
    /// controller (built from the config, seeded from the next state, its
    /// reference blended from the measured force), new closed-loop poles for
    /// the DF controller (the gain changes; the references stay continuous).
    /// On error nothing changes.
    pub fn apply(&mut self, params: &ParamsMsg) -> Result<(), ApplyError> {
        validate_params(&self.config, params)?;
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
    pub fn set_reference(&mut self, setpoint: &SetpointMsg, seq: u64) -> Result<(), ApplyError> {
        validate_setpoint(&self.config, setpoint)?;
        self.reference.set(setpoint, seq);
        Ok(())
    }

    /// The disturbance to compensate this cycle at measured state `x`, and whether it is a fresh estimate.
    fn disturbance(&mut self, fresh: Option<DisturbanceTorques>, x: &State) -> (DisturbanceTorques, bool) {
        let d2_static = self.model.spring_torque_nm(x) - self.model.b2_nms_per_rad * x.dq2_rad_s;
        let fade = self.fade_cycles.max(1);
        if let Some(d) = fresh {
            if self.degraded {
                self.blend_back = self.fade_cycles;
            }
            self.degraded = false;
            self.last_disturbance = Some(d);
            self.cycles_without_estimate = 0;
            if self.blend_back == 0 {
                return (d, true);
            }
            self.blend_back -= 1;
            let w = 1.0 - self.blend_back as f64 / fade as f64;
            let blended = DisturbanceTorques {
                d1_nm: w * d.d1_nm,
                d2_nm: w * d.d2_nm + (1.0 - w) * d2_static,
                d2_dot_nm_s: w * d.d2_dot_nm_s,
                d2_ddot_nm_s2: w * d.d2_ddot_nm_s2,
            };
            return (blended, true);
        }
        self.cycles_without_estimate += 1;
        if self.cycles_without_estimate <= self.hold_cycles {
            if let Some(d) = self.last_disturbance {
                return (d, false);
            }
        }
        self.blend_back = 0;
        self.degraded = true;
        let degraded = self.cycles_without_estimate.saturating_sub(self.hold_cycles);
        let left = (1.0 - degraded as f64 / fade as f64).max(0.0);
        let d1 = self.last_disturbance.map_or(0.0, |d| d.d1_nm * left);
        (DisturbanceTorques { d1_nm: d1, d2_nm: d2_static, d2_dot_nm_s: 0.0, d2_ddot_nm_s2: 0.0 }, false)
    }

    /// The command of cycle `state.seq`, stamped `t_ns`; `estimate` only if it is of the same cycle.
    pub fn on_inputs(&mut self, state: &StateMsg, estimate: Option<&EstimateMsg>, t_ns: u64) -> CommandMsg {
        let x = state.state();
        self.safe_streak = if state.flags & STATE_FLAG_SAFE != 0 { self.safe_streak + 1 } else { 0 };
        if self.safe_streak > RESEED_AFTER_SAFE_CYCLES {
            self.reseed();
        }
        if !self.seeded && x.is_finite() {
            self.controller.reset(&x);
            self.seeded = true;
            if state.seq > 0 {
                let f = self.model.spring_torque_nm(&x);
                self.reference.resume_from(f, state.seq, self.config.controller.resume_blend_s);
            }
        }
        let reference = self.reference.sample(state.seq);
        let fresh = estimate.filter(|e| e.seq == state.seq).and_then(|e| e.torques(&self.model));
        let (d, is_fresh) = self.disturbance(fresh, &x);
        if self.degraded && x.is_finite() {
            self.controller.reset(&x);
        }
        let out = self.controller.step(&ControlInput { x, reference, disturbance: Some(d) });
        let (u_nm, y_rad, x_ref, saturated, fault) = match out {
            Ok(o) => (o.u_nm, o.y_rad, o.x_ref, o.saturated, false),
            Err(_) => (0.0, f64::NAN, [f64::NAN; 4], false, true),
        };
        CommandMsg {
            seq: state.seq,
            t_ns,
            u_nm,
            y_rad,
            f_des: [reference.f_nm, reference.df_nm_s, reference.ddf_nm_s2],
            x_ref,
            saturated: u32::from(saturated),
            fault: u32::from(fault),
            flags: if is_fresh { 0 } else { COMMAND_FLAG_NO_ESTIMATE },
            reserved: 0,
        }
    }
}
