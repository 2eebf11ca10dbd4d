//! One cycle of the controller process, the same in the process and in the
//! in-process harness: seed on the first state, compute u(k) from x(k), the
//! estimate and F_des(k T).

use sea_core::msg::{CommandMsg, EstimateMsg, ParamsMsg, StateMsg};
use sea_core::scenario::Scenario;
use sea_core::{Config, ModelError, NominalModel};

use crate::{AnyController, ControlInput, ForceController};

/// The controller with its reference and seeding logic.
#[derive(Debug, Clone)]
pub struct ControllerStage {
    controller: AnyController,
    scenario: Scenario,
    model: NominalModel,
    period_s: f64,
    seeded: bool,
    poles_rad_s: [f64; 4],
    design: sea_core::config::GainDesign,
}

impl ControllerStage {
    /// An unseeded controller from the config.
    pub fn new(config: &Config) -> Result<Self, ModelError> {
        Ok(Self {
            controller: AnyController::from_config(config)?,
            scenario: Scenario::from_config(&config.scenario),
            model: config.nominal,
            period_s: config.timing.sample_period_s,
            seeded: false,
            poles_rad_s: config.controller.poles_rad_s,
            design: config.controller.gain_design,
        })
    }

    /// Re-seed from the next state.
    pub fn reseed(&mut self) {
        self.seeded = false;
    }

    /// Apply a parameter request between cycles: new closed-loop poles for
    /// the DF controller (the gain changes; the references stay continuous).
    pub fn apply(&mut self, params: &ParamsMsg) -> Result<(), ModelError> {
        if let AnyController::DfDob(c) = &mut self.controller {
            if params.poles_rad_s != self.poles_rad_s {
                c.set_poles(&params.poles_rad_s, self.design)?;
                self.poles_rad_s = params.poles_rad_s;
            }
        }
        Ok(())
    }

    /// The command of cycle `state.seq`, stamped `t_ns`; `estimate` only if it is of the same cycle.
    pub fn on_inputs(&mut self, state: &StateMsg, estimate: Option<&EstimateMsg>, t_ns: u64) -> CommandMsg {
        let x = state.state();
        if !self.seeded && x.is_finite() {
            self.controller.reset(&x);
            self.seeded = true;
        }
        let reference = self.scenario.sample(state.seq as f64 * self.period_s);
        let disturbance = estimate.filter(|e| e.seq == state.seq).and_then(|e| e.torques(&self.model));
        let out = self.controller.step(&ControlInput { x, reference, disturbance });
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
        }
    }
}
