//! The in-process closed loop: the same plant, observer and controller code
//! the processes run, called in the cycle order of SYSTEM.md with no IPC.
//!
//! Cycle k: the plant's sensors give x(k); the observer updates with x(k) and
//! u(k-1); the controller computes u(k) from x(k), the estimate and F_des(t_k);
//! the plant integrates u(k) over [t_k, t_k+1).

use controller::{AnyController, ControlInput, ForceController};
use drive_io::SimPlant;
use observer::DisturbanceObserver;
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

/// The closed loop assembled from a validated config.
#[derive(Debug, Clone)]
pub struct Harness {
    config: Config,
    scenario: Scenario,
    plant: SimPlant,
    observer: DisturbanceObserver,
    controller: AnyController,
    supervisor: supervisor::Latch,
    trip_time_s: Option<f64>,
    u_prev_nm: f64,
    k: u64,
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
}

impl Harness {
    /// Assemble plant, observer and controller; everything starts at rest.
    pub fn new(config: &Config) -> Result<Self, HarnessError> {
        let t = config.timing.sample_period_s;
        Ok(Self {
            config: config.clone(),
            scenario: Scenario::from_config(&config.scenario),
            plant: SimPlant::new(&config.plant, t),
            observer: DisturbanceObserver::new(&config.nominal, t, &config.observer)?,
            controller: AnyController::from_config(config)?,
            supervisor: supervisor::Latch::default(),
            trip_time_s: None,
            u_prev_nm: 0.0,
            k: 0,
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

    /// The config the loop was built from.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Mutable access to the observer (bandwidth changes between cycles).
    pub fn observer_mut(&mut self) -> &mut DisturbanceObserver {
        &mut self.observer
    }

    /// Run one cycle and return its sample.
    pub fn cycle(&mut self) -> Sample {
        let t = self.k as f64 * self.config.timing.sample_period_s;
        let truth = self.plant.true_state();
        let f_spring_nm = self.plant.spring_torque_nm();
        let f_ext_nm = self.plant.contact_torque_nm();
        let x = self.plant.measure();
        if self.k == 0 {
            self.observer.reset(&x);
            self.controller.reset(&x);
        }
        let estimate = match self.observer.update(&x, self.u_prev_nm) {
            Ok(e) => Some(*e),
            Err(_) => None,
        };
        let disturbance = estimate.map(|e| e.torques(&self.config.nominal));
        let reference = self.scenario.sample(t);
        let out = self.controller.step(&ControlInput { x, reference, disturbance });
        let (u_cmd, y_rad, saturated, fault) = match out {
            Ok(o) => (o.u_nm, o.y_rad, o.saturated, false),
            Err(_) => (0.0, f64::NAN, false, true),
        };
        let check = supervisor::Inputs { x, u_nm: u_cmd, disturbance };
        let tripped = self.supervisor.update(&self.config.supervisor, &check).is_some();
        if tripped && self.trip_time_s.is_none() {
            self.trip_time_s = Some(t);
        }
        let applied = self.plant.step(if tripped { 0.0 } else { u_cmd });
        self.u_prev_nm = applied.u_nm;
        self.k += 1;
        let d = disturbance.unwrap_or_default();
        Sample {
            t_s: t,
            f_des_nm: reference.f_nm,
            f_spring_nm,
            u_nm: applied.u_nm,
            d1_hat_nm: d.d1_nm,
            d2_hat_nm: d.d2_nm,
            y_rad,
            q1_rad: truth.q1_rad,
            q2_rad: truth.q2_rad,
            dq1_rad_s: truth.dq1_rad_s,
            dq2_rad_s: truth.dq2_rad_s,
            f_ext_nm,
            f_meas_nm: self.config.nominal.spring_torque_nm(&x),
            saturated,
            fault: fault || applied.rejected,
            tripped,
        }
    }

    /// The supervisor's latched trip and when it happened, if any.
    pub fn trip(&self) -> Option<(f64, supervisor::Trip)> {
        self.supervisor.trip().zip(self.trip_time_s).map(|(t, at)| (at, t))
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
