//! The in-process closed loop: the same plant, observer and controller code
//! the processes run, called in the cycle order of SYSTEM.md with no IPC.
//!
//! Cycle k: the plant's sensors give x(k); the supervisor answers it with the
//! heartbeat of cycle k (having checked the estimate and command of k-1); the
//! observer updates with x(k) and u(k-1); the controller computes u(k) from
//! x(k), the estimate and F_des(t_k); the plant integrates u(k) over
//! [t_k, t_k+1) if the heartbeat enables torque, else the safe state.

use controller::stage::ControllerStage;
use drive_io::stage::DriveStage;
use observer::stage::ObserverStage;
use sea_core::msg::{CommandMsg, EstimateMsg, ParamsMsg, SafetyMsg, StateMsg};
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
}

/// A model or design error while assembling the loop.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// The controller could not be designed.
    #[error("controller: {0}")]
    Controller(#[from] sea_core::ModelError),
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
    estimate: &EstimateMsg,
    command: &CommandMsg,
    applied_nm: f64,
    model: &sea_core::NominalModel,
    tripped: bool,
    period_s: f64,
) -> Sample {
    let d = estimate.torques(model).unwrap_or_default();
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
    }
}

impl Harness {
    /// Assemble plant, observer and controller; everything starts at rest.
    pub fn new(config: &Config) -> Result<Self, HarnessError> {
        Ok(Self {
            config: config.clone(),
            scenario: Scenario::from_config(&config.scenario),
            drive: DriveStage::new(config),
            observer: ObserverStage::new(config)?,
            controller: ControllerStage::new(config)?,
            supervisor: supervisor::stage::SupervisorStage::new(config),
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

    /// Run one cycle and return its sample.
    pub fn cycle(&mut self) -> Sample {
        let (state, safety, estimate, command) = self.exchange();
        let finish = self.drive.decide(Some((command.u_nm, 0.0)), Some(&safety));
        let applied = self.drive.finish(finish);
        let tripped = safety.enable == 0;
        let period = self.config.timing.sample_period_s;
        sample_of(&state, &estimate, &command, applied.u_nm, &self.config.nominal, tripped, period)
    }

    /// The four messages of the current cycle (drive-io sample, heartbeat, estimate, command).
    fn exchange(&mut self) -> (StateMsg, SafetyMsg, EstimateMsg, CommandMsg) {
        let t_ns = self.drive.seq() * (self.config.timing.sample_period_s * 1e9).round() as u64;
        let state = self.drive.sample(t_ns);
        let safety = self.supervisor.on_state(&state, t_ns);
        let estimate = self.observer.on_state(&state, t_ns);
        self.supervisor.on_estimate(&estimate);
        let command = self.controller.on_inputs(&state, Some(&estimate), t_ns);
        self.supervisor.on_command(&command);
        (state, safety, estimate, command)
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
