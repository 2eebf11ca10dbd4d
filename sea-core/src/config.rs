//! Configuration: TOML with `deny_unknown_fields`, layered as
//! built-in defaults (`config/default.toml`, `config/baselines.toml`) <- user
//! file <- `--set key=value` overrides, then validated as a whole.
//!
//! A [`Config`] can only be obtained through [`Config::load`] (or
//! [`Config::default`]), so every `Config` in the program has passed
//! [`Config::validate`].

use serde::{Deserialize, Serialize};

use crate::{ConfigError, NominalModel};

/// The built-in default configuration (`config/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");
/// The built-in baseline gains (`config/baselines.toml`, written by `sea tune`).
pub const BASELINES_TOML: &str = include_str!("../../config/baselines.toml");

/// The longest `controller.fit_window_cycles` (the extrapolation's fixed history).
pub const FIT_WINDOW_MAX_CYCLES: u32 = 64;

/// The whole configuration of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Sampling.
    pub timing: TimingConfig,
    /// The model observer and controller assume.
    pub nominal: NominalModel,
    /// Disturbance observer.
    pub observer: ObserverConfig,
    /// Force controller and baselines.
    pub controller: ControllerConfig,
    /// The simulated plant (true parameters, sensing, environment).
    pub plant: PlantConfig,
    /// The force reference.
    pub scenario: ScenarioConfig,
    /// Safety limits (latched trips, safe state = zero torque).
    pub supervisor: SupervisorConfig,
    /// The cycle owner's fallback and deadline.
    pub drive: DriveConfig,
    /// How the stages of the process stack wait for their inputs.
    pub stack: StackConfig,
}

/// How observer and controller wait in realtime mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitMode {
    /// Absolute-deadline sleep to just before the input is due, then poll.
    Poll,
    /// Block on the iceoryx2 event.
    Event,
}

/// Scheduling of the process stack.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackConfig {
    /// How the controller waits for the state.
    pub controller_wait: WaitMode,
    /// The controller wakes this long before the state is due, µs.
    pub wake_lead_us: f64,
    /// It polls for at most this long after the state was due, µs.
    pub spin_us: f64,
    /// drive-io polls for the command this long before sleeping between looks, µs.
    pub drive_spin_us: f64,
    /// A prediction not in when its state is (the observer is late) is
    /// waited for until this long after the state's sample instant, µs.
    pub prediction_wait_us: f64,
    /// SCHED_FIFO priority per process (`sea up`, realtime), 1..=99.
    pub priority: RolePriorities,
    /// CPU per process (-1: any), for `sea up` in realtime.
    pub cpu: RoleCpus,
}

/// A SCHED_FIFO priority for each process `sea up` starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RolePriorities {
    /// drive-io (the clock).
    pub drive_io: i32,
    /// The observer.
    pub observer: i32,
    /// The controller.
    pub controller: i32,
    /// The supervisor.
    pub supervisor: i32,
    /// `sea up` itself (the recorder).
    pub launcher: i32,
}

impl RolePriorities {
    /// The priority of `role`'s process (0 for the dashboard: the default scheduler).
    pub fn of(&self, role: crate::msg::Role) -> i32 {
        use crate::msg::Role;
        match role {
            Role::DriveIo => self.drive_io,
            Role::Observer => self.observer,
            Role::Controller => self.controller,
            Role::Supervisor => self.supervisor,
            Role::Tui => 0,
        }
    }
}

/// A CPU for each process `sea up` starts (-1: let the scheduler choose).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoleCpus {
    /// drive-io.
    pub drive_io: i32,
    /// The observer.
    pub observer: i32,
    /// The controller.
    pub controller: i32,
    /// The supervisor.
    pub supervisor: i32,
}

impl RoleCpus {
    /// The CPU of `role`'s process, if pinned.
    pub fn of(&self, role: crate::msg::Role) -> Option<usize> {
        use crate::msg::Role;
        let cpu = match role {
            Role::DriveIo => self.drive_io,
            Role::Observer => self.observer,
            Role::Controller => self.controller,
            Role::Supervisor => self.supervisor,
            Role::Tui => -1,
        };
        usize::try_from(cpu).ok()
    }
}

/// drive-io settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// Cycles drive-io goes on without a fresh command, on the controller's
    /// horizon (`u = u_ff - K (x - x_ref)` from the measured state), before the
    /// safe state; at most `HORIZON_CAPACITY`.
    pub command_budget_cycles: u32,
    /// Deadline for the command of a cycle, as a fraction of the period.
    pub deadline_fraction: f64,
    /// drive-io's own torque clamp, whatever the controller sends, N m.
    pub torque_limit_nm: f64,
    /// What the safe state does.
    pub safe_state: SafeState,
    /// Motor-velocity damping of the damped stop, N m s/rad.
    pub damping_nms_per_rad: f64,
    /// Where torque goes and measurements come from.
    pub backend: DriveBackend,
    /// The EtherCAT drive (used with `backend = "ethercat"`).
    pub ethercat: EthercatConfig,
}

/// drive-io's backend: the simulated plant or a real drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriveBackend {
    /// The simulated two-mass plant in drive-io.
    Sim,
    /// A CiA 402 drive on EtherCAT in cyclic synchronous torque mode.
    Ethercat,
}

impl DriveBackend {
    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Ethercat => "ethercat",
        }
    }
}

/// A CiA 402 drive on EtherCAT: interface, identity, scaling, objects, timeouts.
///
/// Sign conventions are those of sea-core: positive target torque drives q1
/// positive, positive counts are positive angles. A drive counting the other
/// way is handled with negative `*_counts_per_rev` or `rated_torque_nm`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EthercatConfig {
    /// Network interface of the EtherCAT segment (a raw socket: root or CAP_NET_RAW).
    pub interface: String,
    /// Vendor id the drive must report (0 = any).
    pub vendor_id: u32,
    /// Product code the drive must report (0 = any).
    pub product_code: u32,
    /// Rated torque (0x6076): 1000 per mille of 0x6071 and 0x6077, N m.
    pub rated_torque_nm: f64,
    /// Max torque (0x6072) written at bring-up, per mille of the rated torque.
    pub max_torque_permille: u16,
    /// Quick-stop option code (0x605A) written at bring-up.
    pub quick_stop_option: i16,
    /// Fault reaction option code (0x605E) written at bring-up.
    pub fault_reaction_option: i16,
    /// Motor encoder (0x6064) counts per revolution of q1.
    pub motor_counts_per_rev: f64,
    /// Motor velocity (0x606C) units per rad/s of q1'.
    pub velocity_units_per_rad_s: f64,
    /// Link encoder counts per revolution of q2.
    pub link_counts_per_rev: f64,
    /// Object index of the link encoder (i32 counts), e.g. 0x60E4.
    pub link_encoder_index: u16,
    /// Object subindex of the link encoder.
    pub link_encoder_subindex: u8,
    /// RxPDO mapping object (outputs), 0x1600-0x17FF.
    pub rx_pdo_index: u16,
    /// TxPDO mapping object (inputs), 0x1A00-0x1BFF.
    pub tx_pdo_index: u16,
    /// Low-pass on the link velocity from link-encoder differences, Hz (0 = none).
    pub link_velocity_filter_hz: f64,
    /// Distributed clocks with SYNC0 at the cycle period.
    pub distributed_clocks: bool,
    /// Time each bring-up step (AL transition, CiA 402 state) may take, s.
    pub bring_up_timeout_s: f64,
    /// Time the cyclic exchange may take before the cycle counts as lost, as a fraction of the period.
    pub exchange_timeout_fraction: f64,
    /// Cycles of zero torque before a quick stop when torque is not enabled.
    pub quick_stop_after_cycles: u32,
}

/// drive-io's safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafeState {
    /// Torque off.
    ZeroTorque,
    /// u = -damping q1' (clamped), bringing the motor to rest.
    Damped,
}

/// What the supervisor does when the observer is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObserverLoss {
    /// Trip (safe state until an operator reset).
    Trip,
    /// Let the controller continue without disturbance compensation (flagged).
    Continue,
}

/// Safety limits the supervisor rules check every cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Check the limits at all (off only for idealised verification runs).
    pub enabled: bool,
    /// Largest allowed |torque command|, N m.
    pub torque_max_nm: f64,
    /// Largest allowed |q1 - q2| (measured), rad.
    pub deflection_max_rad: f64,
    /// Largest allowed |q2'| (measured), rad/s.
    pub link_speed_max_rad_s: f64,
    /// Lowest allowed link angle, rad.
    pub link_position_min_rad: f64,
    /// Highest allowed link angle, rad.
    pub link_position_max_rad: f64,
    /// Largest plausible |d1^| or |d2^|, N m.
    pub disturbance_max_nm: f64,
    /// A process whose newest message is this many cycles old is flagged stale
    /// (detection; it trips only beyond its budget).
    pub stale_cycles: u32,
    /// Each heartbeat that enables torque leases it for this many cycles
    /// after its own: drive-io goes to the safe state when the lease runs out.
    pub lease_cycles: u32,
    /// drive-io silent (by the wall clock) for more than this many cycles trips.
    pub drive_io_budget_cycles: u32,
    /// The observer silent for more than this many cycles trips (or, with
    /// `observer_loss = "continue"`, is flagged degraded). The controller
    /// covers it meanwhile; the controller itself trips beyond
    /// `drive.command_budget_cycles`, the budget drive-io covers it for.
    pub observer_budget_cycles: u32,
    /// This many drive-io deadline misses in a row trip.
    pub miss_streak_max: u32,
    /// Reaction to a lost observer.
    pub observer_loss: ObserverLoss,
}

/// Sampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// Control sample period T, s.
    pub sample_period_s: f64,
}

/// How the measured state enters the exact discretisation of the observer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StateHold {
    /// Held constant at the start-of-sample value.
    Zoh,
    /// Linear between consecutive samples.
    Foh,
    /// The nominal model, driven by the held torque and the current
    /// disturbance estimates, reconstructs x between samples; a linear
    /// correction makes it end on the measured sample. Exact when the model
    /// and the estimates are.
    Model,
}

/// Disturbance-observer settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverConfig {
    /// DOb bandwidth g, rad/s (triple pole at -g).
    pub bandwidth_rad_s: f64,
    /// Largest allowed `g T`.
    pub max_gt: f64,
    /// State hold used in the discretisation.
    pub state_hold: StateHold,
}

impl ObserverConfig {
    /// Largest bandwidth allowed at sample period `period_s`, rad/s.
    pub fn max_bandwidth_rad_s(&self, period_s: f64) -> f64 {
        self.max_gt / period_s
    }
}

/// Which force controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Differential-flatness references + state feedback + second-order DOb.
    Dfdob,
    /// PID on spring torque with feed-forward.
    Pid,
    /// Cascade: outer force loop, inner motor-velocity loop.
    Cascade,
    /// Cascade with a disturbance observer on the motor-velocity loop.
    Vdob,
}

impl ControllerKind {
    /// Every kind, in report order.
    pub const ALL: [ControllerKind; 4] = [Self::Dfdob, Self::Pid, Self::Cascade, Self::Vdob];

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dfdob => "dfdob",
            Self::Pid => "pid",
            Self::Cascade => "cascade",
            Self::Vdob => "vdob",
        }
    }
}

/// How the disturbance estimate is extrapolated over cycles without one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Extrapolation {
    /// The observer's own model: `d + iT d' + (iT)^2/2 d''` (CONTROL.md section 2).
    Derivatives,
    /// A least-squares line through the last `fit_window_cycles` estimates.
    Fit,
}

/// How the feedback gain K is designed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GainDesign {
    /// Ackermann on the continuous (A, B): eig(A - B K) = poles.
    Continuous,
    /// Ackermann on the zero-order-hold (Φ, Γ): eig(Φ - Γ K) = exp(poles T).
    Discrete,
}

/// Controller settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Which controller runs.
    pub kind: ControllerKind,
    /// Closed-loop poles of `A - B K`, rad/s.
    pub poles_rad_s: [f64; 4],
    /// How K is computed from the poles.
    pub gain_design: GainDesign,
    /// Advance the DF feed-forward to the middle of the torque hold interval.
    pub zoh_compensation: bool,
    /// Output limit of every controller, N m.
    pub u_max_nm: f64,
    /// Without a prediction (observer late or lost) the estimate is
    /// extrapolated this many cycles, then the controller runs as a
    /// deflection controller (and blends back when estimates return).
    pub extrapolation_cycles: u32,
    /// How the estimate is extrapolated (also in the horizon for drive-io).
    pub extrapolation: Extrapolation,
    /// Estimates the `fit` extrapolation uses, cycles (2..=64).
    pub fit_window_cycles: u32,
    /// Beyond the budget, d1^ fades to zero over this time (and back in when estimates return), s.
    pub observer_loss_fade_s: f64,
    /// After a re-seed (torque back, restart) the reference blends from the measured force over this time, s.
    pub resume_blend_s: f64,
    /// PID baseline gains.
    pub pid: PidGains,
    /// Cascade baseline gains.
    pub cascade: CascadeGains,
    /// Velocity-loop DOb baseline gains.
    pub vdob: VdobGains,
}

/// `u = F_des + kp e + ki ∫e + kd e'` with `e = F_des - F_spring`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain, N m per N m.
    pub kp: f64,
    /// Integral gain, 1/s.
    pub ki_per_s: f64,
    /// Derivative gain, s.
    pub kd_s: f64,
    /// Low-pass on the derivative, Hz.
    pub derivative_filter_hz: f64,
}

/// Outer PI force loop giving a motor-velocity reference, inner PI velocity loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CascadeGains {
    /// Force error to velocity reference, rad/s per N m.
    pub force_kp_rad_per_nms: f64,
    /// Integrated force error to velocity reference, rad/s per N m s.
    pub force_ki_rad_per_nms2: f64,
    /// Velocity error to torque, N m s/rad.
    pub velocity_kp_nms_per_rad: f64,
    /// Integrated velocity error to torque, N m/rad.
    pub velocity_ki_nm_per_rad: f64,
}

/// Outer PI force loop, inner P velocity loop made robust by a first-order
/// disturbance observer on the motor (the classical velocity-loop DOb).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdobGains {
    /// Force error to velocity reference, rad/s per N m.
    pub force_kp_rad_per_nms: f64,
    /// Integrated force error to velocity reference, rad/s per N m s.
    pub force_ki_rad_per_nms2: f64,
    /// Velocity-loop bandwidth (u = m1 w (w_ref - q1')), rad/s.
    pub velocity_bandwidth_rad_s: f64,
    /// Bandwidth of the motor-side DOb's Q filter, rad/s.
    pub dob_bandwidth_rad_s: f64,
}

/// The simulated plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// True physical parameters (may differ from `nominal`).
    pub model: NominalModel,
    /// Motor Coulomb friction, N m.
    pub coulomb_nm: f64,
    /// Motor breakaway (static) friction, N m; `>= coulomb_nm`.
    pub breakaway_nm: f64,
    /// Stribeck velocity, rad/s.
    pub stribeck_velocity_rad_s: f64,
    /// Width of the tanh that replaces sign(q1'), rad/s.
    pub friction_smoothing_rad_s: f64,
    /// Total dead band in the spring, rad.
    pub backlash_rad: f64,
    /// Motor torque saturation, N m.
    pub tau_max_nm: f64,
    /// RK4 substeps per control sample.
    pub substeps: u32,
    /// Encoders and measurement noise.
    pub encoder: EncoderConfig,
    /// What the link touches.
    pub environment: EnvironmentConfig,
}

/// Encoders, noise and velocity estimation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Motor encoder resolution, counts per revolution (0 = ideal).
    pub motor_counts_per_rev: u32,
    /// Link encoder resolution, counts per revolution (0 = ideal).
    pub link_counts_per_rev: u32,
    /// Standard deviation of white noise added before quantisation, rad.
    pub noise_std_rad: f64,
    /// Cut-off of the low-pass on finite-difference velocities, Hz (0 = none).
    pub velocity_filter_hz: f64,
    /// Where velocities come from.
    pub velocity: VelocitySource,
    /// Seed of the noise generator.
    pub seed: u64,
}

/// How the simulated sensors produce velocities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VelocitySource {
    /// Backward difference of the measured angles, low-pass filtered (as a real drive).
    FilteredDifference,
    /// The true velocities (plus noise): an idealised sensor for verification.
    Exact,
}

/// Kind of link-side environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnvironmentKind {
    /// No contact.
    Free,
    /// Soft pad (sponge) then a stiff stop (metal), unilateral.
    SpongeMetal,
}

/// Link-side contact model: unilateral spring-dampers that push back on `q2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// Which environment.
    pub kind: EnvironmentKind,
    /// Link angle at which the sponge is touched, rad.
    pub sponge_q2_rad: f64,
    /// Sponge stiffness, N m/rad.
    pub sponge_stiffness_nm_per_rad: f64,
    /// Sponge damping, N m s/rad.
    pub sponge_damping_nms_per_rad: f64,
    /// Link angle at which the metal stop is touched, rad (> sponge).
    pub metal_q2_rad: f64,
    /// Metal stiffness, N m/rad.
    pub metal_stiffness_nm_per_rad: f64,
    /// Metal damping, N m s/rad.
    pub metal_damping_nms_per_rad: f64,
}

/// Name of a force-reference scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ScenarioName {
    /// The regulation step sequence.
    #[serde(rename = "steps")]
    Steps,
    /// 7 + 3 sin(2 pi t) mN m.
    #[serde(rename = "sine-1hz")]
    Sine1Hz,
    /// 7 + 3 sin(10 pi t) mN m.
    #[serde(rename = "sine-5hz")]
    Sine5Hz,
    /// Linear chirp around the offset.
    #[serde(rename = "chirp")]
    Chirp,
}

impl ScenarioName {
    /// Every scenario.
    pub const ALL: [ScenarioName; 4] = [Self::Steps, Self::Sine1Hz, Self::Sine5Hz, Self::Chirp];

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Steps => "steps",
            Self::Sine1Hz => "sine-1hz",
            Self::Sine5Hz => "sine-5hz",
            Self::Chirp => "chirp",
        }
    }
}

/// Force-reference scenario settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Which scenario.
    pub name: ScenarioName,
    /// Run length, s (0 = the scenario's natural length).
    pub duration_s: f64,
    /// Step levels, N m.
    pub levels_nm: Vec<f64>,
    /// Hold per step level, s.
    pub hold_s: f64,
    /// Step prefilter bandwidth, rad/s (0 = raw steps).
    pub prefilter_rad_s: f64,
    /// Offset of sines and chirp, N m.
    pub offset_nm: f64,
    /// Amplitude of sines and chirp, N m.
    pub amplitude_nm: f64,
    /// Fade-in of sines and chirp, s.
    pub onset_s: f64,
    /// Chirp start frequency, Hz.
    pub chirp_f0_hz: f64,
    /// Chirp end frequency, Hz.
    pub chirp_f1_hz: f64,
    /// Chirp sweep time, s.
    pub chirp_sweep_s: f64,
}

impl Default for Config {
    /// The built-in defaults (always valid; a test proves it).
    fn default() -> Self {
        match Config::load(None, &[]) {
            Ok(c) => c,
            Err(e) => unreachable!("built-in config is invalid: {e}"),
        }
    }
}

impl Config {
    /// Build a validated config: defaults, then the user TOML text (if any),
    /// then `key=value` overrides (dotted keys, TOML values; bare words are strings).
    pub fn load(user_toml: Option<&str>, sets: &[String]) -> Result<Config, ConfigError> {
        let mut table = parse_table(DEFAULT_TOML)?;
        merge(&mut table, parse_table(BASELINES_TOML)?);
        if let Some(text) = user_toml {
            merge(&mut table, parse_table(text)?);
        }
        for assignment in sets {
            apply_set(&mut table, assignment)?;
        }
        let config: Config = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| ConfigError::Parse(format!("`{}`: {}", e.path(), e.inner())))?;
        config.validate()?;
        Ok(config)
    }

    /// This config with extra `key=value` overrides applied and re-validated.
    pub fn with_sets(&self, sets: &[String]) -> Result<Config, ConfigError> {
        let text = self.to_toml();
        Config::load(Some(&text), sets)
    }

    /// How many cycles `role` may be late or silent before it counts as hung:
    /// the controller is covered by drive-io's horizon, the observer by the
    /// controller's extrapolation, the supervisor by its lease; drive-io's
    /// silence trips beyond its own. None for the dashboard (nobody waits for it).
    pub fn budget_cycles(&self, role: crate::msg::Role) -> Option<u32> {
        use crate::msg::Role;
        let sv = &self.supervisor;
        match role {
            Role::Controller => Some(self.drive.command_budget_cycles),
            Role::Observer => Some(sv.observer_budget_cycles),
            Role::Supervisor => Some(sv.lease_cycles),
            Role::DriveIo => Some(sv.drive_io_budget_cycles),
            Role::Tui => None,
        }
    }

    /// The `--set` overrides that move this config to `rate_hz` with the same
    /// timing in seconds: the sample period, every `_cycles` budget and window
    /// scaled by the rate ratio (the command budget at most the horizon a
    /// command carries), the stack's waits (µs) as the same fractions of the
    /// period. Applied before a user's own overrides, which win.
    pub fn at_rate(&self, rate_hz: f64) -> Vec<String> {
        let ratio = rate_hz * self.timing.sample_period_s;
        let cycles = |n: u32| ((f64::from(n) * ratio).round() as u32).max(1);
        let us = |v: f64| v / ratio;
        let (sv, dr, ct, st) = (&self.supervisor, &self.drive, &self.controller, &self.stack);
        let cap = crate::msg::HORIZON_CAPACITY as u32;
        vec![
            format!("timing.sample_period_s={:e}", 1.0 / rate_hz),
            format!("drive.command_budget_cycles={}", cycles(dr.command_budget_cycles).min(cap)),
            format!("drive.ethercat.quick_stop_after_cycles={}", cycles(dr.ethercat.quick_stop_after_cycles)),
            format!("supervisor.stale_cycles={}", cycles(sv.stale_cycles)),
            format!("supervisor.lease_cycles={}", cycles(sv.lease_cycles)),
            format!("supervisor.drive_io_budget_cycles={}", cycles(sv.drive_io_budget_cycles)),
            format!("supervisor.observer_budget_cycles={}", cycles(sv.observer_budget_cycles)),
            format!("supervisor.miss_streak_max={}", cycles(sv.miss_streak_max)),
            format!("controller.extrapolation_cycles={}", cycles(ct.extrapolation_cycles)),
            format!("controller.fit_window_cycles={}", cycles(ct.fit_window_cycles).clamp(2, FIT_WINDOW_MAX_CYCLES)),
            format!("stack.wake_lead_us={:e}", us(st.wake_lead_us)),
            format!("stack.spin_us={:e}", us(st.spin_us)),
            format!("stack.drive_spin_us={:e}", us(st.drive_spin_us)),
            format!("stack.prediction_wait_us={:e}", us(st.prediction_wait_us)),
        ]
    }

    /// The full config as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Check every value against its allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = self.timing.sample_period_s;
        check("timing.sample_period_s", t, t > 0.0 && t <= 0.1, "> 0 and <= 0.1 s")?;
        validate_model("nominal", &self.nominal)?;
        validate_model("plant.model", &self.plant.model)?;

        let o = &self.observer;
        check("observer.max_gt", o.max_gt, o.max_gt > 0.0 && o.max_gt <= 10.0, "> 0 and <= 10")?;
        let gmax = o.max_bandwidth_rad_s(t);
        let g = o.bandwidth_rad_s;
        check(
            "observer.bandwidth_rad_s",
            g,
            g > 0.0 && g <= gmax,
            &format!("> 0 and <= {gmax} rad/s (observer.max_gt / T)"),
        )?;

        let c = &self.controller;
        let pmax = 1.0 / t;
        for (i, &p) in c.poles_rad_s.iter().enumerate() {
            let key = format!("controller.poles_rad_s[{i}]");
            check(&key, p, p < 0.0 && p >= -pmax, &format!("< 0 and >= -{pmax} rad/s (|p| T <= 1)"))?;
        }
        positive("controller.u_max_nm", c.u_max_nm)?;
        let ex = c.extrapolation_cycles as f64;
        check("controller.extrapolation_cycles", ex, ex <= 1000.0, "an integer in 0..=1000")?;
        let w = f64::from(c.fit_window_cycles);
        let max = f64::from(FIT_WINDOW_MAX_CYCLES);
        check(
            "controller.fit_window_cycles",
            w,
            (2.0..=max).contains(&w),
            &format!("an integer in 2..={FIT_WINDOW_MAX_CYCLES}"),
        )?;
        let fade = c.observer_loss_fade_s;
        check("controller.observer_loss_fade_s", fade, (0.0..=10.0).contains(&fade), ">= 0 and <= 10 s")?;
        let blend = c.resume_blend_s;
        check("controller.resume_blend_s", blend, (0.0..=10.0).contains(&blend), ">= 0 and <= 10 s")?;
        non_negative("controller.pid.kp", c.pid.kp)?;
        non_negative("controller.pid.ki_per_s", c.pid.ki_per_s)?;
        non_negative("controller.pid.kd_s", c.pid.kd_s)?;
        below_nyquist("controller.pid.derivative_filter_hz", c.pid.derivative_filter_hz, t)?;
        non_negative("controller.cascade.force_kp_rad_per_nms", c.cascade.force_kp_rad_per_nms)?;
        non_negative("controller.cascade.force_ki_rad_per_nms2", c.cascade.force_ki_rad_per_nms2)?;
        non_negative("controller.cascade.velocity_kp_nms_per_rad", c.cascade.velocity_kp_nms_per_rad)?;
        non_negative("controller.cascade.velocity_ki_nm_per_rad", c.cascade.velocity_ki_nm_per_rad)?;
        non_negative("controller.vdob.force_kp_rad_per_nms", c.vdob.force_kp_rad_per_nms)?;
        non_negative("controller.vdob.force_ki_rad_per_nms2", c.vdob.force_ki_rad_per_nms2)?;
        let wmax = 1.0 / t;
        let vb = c.vdob.velocity_bandwidth_rad_s;
        check(
            "controller.vdob.velocity_bandwidth_rad_s",
            vb,
            vb >= 0.0 && vb <= wmax,
            &format!(">= 0 and <= {wmax} rad/s"),
        )?;
        let db = c.vdob.dob_bandwidth_rad_s;
        check("controller.vdob.dob_bandwidth_rad_s", db, db > 0.0 && db <= wmax, &format!("> 0 and <= {wmax} rad/s"))?;

        let p = &self.plant;
        non_negative("plant.coulomb_nm", p.coulomb_nm)?;
        non_negative("plant.breakaway_nm", p.breakaway_nm)?;
        ordered("plant.coulomb_nm", p.coulomb_nm, "plant.breakaway_nm", p.breakaway_nm, true)?;
        positive("plant.stribeck_velocity_rad_s", p.stribeck_velocity_rad_s)?;
        positive("plant.friction_smoothing_rad_s", p.friction_smoothing_rad_s)?;
        // Explicit RK4 is stable on the friction's steepest slope (breakaway / eps) / m1
        // only while h * slope / m1 < 2.7 (the real-axis limit is 2.785).
        let h = t / p.substeps.max(1) as f64;
        let eps_min = h * p.breakaway_nm.max(p.coulomb_nm) / (2.7 * p.model.m1_kgm2);
        let eps = p.friction_smoothing_rad_s;
        check(
            "plant.friction_smoothing_rad_s",
            eps,
            eps >= eps_min,
            &format!(">= {eps_min:.4} rad/s for a stable RK4 at these substeps (or raise plant.substeps)"),
        )?;
        non_negative("plant.backlash_rad", p.backlash_rad)?;
        positive("plant.tau_max_nm", p.tau_max_nm)?;
        let s = p.substeps as f64;
        check("plant.substeps", s, (1.0..=1000.0).contains(&s), "an integer in 1..=1000")?;
        let e = &p.encoder;
        for (key, counts) in [
            ("plant.encoder.motor_counts_per_rev", e.motor_counts_per_rev),
            ("plant.encoder.link_counts_per_rev", e.link_counts_per_rev),
        ] {
            let v = counts as f64;
            check(key, v, counts == 0 || counts >= 16, "0 (ideal) or >= 16")?;
        }
        non_negative("plant.encoder.noise_std_rad", e.noise_std_rad)?;
        below_nyquist("plant.encoder.velocity_filter_hz", e.velocity_filter_hz, t)?;
        let env = &p.environment;
        finite_ordered(
            "plant.environment.sponge_q2_rad",
            env.sponge_q2_rad,
            "plant.environment.metal_q2_rad",
            env.metal_q2_rad,
        )?;
        non_negative("plant.environment.sponge_stiffness_nm_per_rad", env.sponge_stiffness_nm_per_rad)?;
        non_negative("plant.environment.sponge_damping_nms_per_rad", env.sponge_damping_nms_per_rad)?;
        non_negative("plant.environment.metal_stiffness_nm_per_rad", env.metal_stiffness_nm_per_rad)?;
        non_negative("plant.environment.metal_damping_nms_per_rad", env.metal_damping_nms_per_rad)?;

        let sv = &self.supervisor;
        positive("supervisor.torque_max_nm", sv.torque_max_nm)?;
        positive("supervisor.deflection_max_rad", sv.deflection_max_rad)?;
        positive("supervisor.link_speed_max_rad_s", sv.link_speed_max_rad_s)?;
        finite_ordered(
            "supervisor.link_position_min_rad",
            sv.link_position_min_rad,
            "supervisor.link_position_max_rad",
            sv.link_position_max_rad,
        )?;
        positive("supervisor.disturbance_max_nm", sv.disturbance_max_nm)?;
        let stale = sv.stale_cycles as f64;
        check("supervisor.stale_cycles", stale, (1.0..=10_000.0).contains(&stale), "an integer in 1..=10000")?;
        let lease = sv.lease_cycles as f64;
        check("supervisor.lease_cycles", lease, (1.0..=10_000.0).contains(&lease), "an integer in 1..=10000")?;
        for (key, v) in [
            ("supervisor.drive_io_budget_cycles", sv.drive_io_budget_cycles),
            ("supervisor.observer_budget_cycles", sv.observer_budget_cycles),
        ] {
            check(key, f64::from(v), (1..=10_000).contains(&v), "an integer in 1..=10000")?;
        }
        let streak = sv.miss_streak_max as f64;
        check("supervisor.miss_streak_max", streak, (1.0..=10_000.0).contains(&streak), "an integer in 1..=10000")?;

        let dr = &self.drive;
        // A stall within the command budget must not trip the miss streak.
        ordered(
            "drive.command_budget_cycles",
            f64::from(dr.command_budget_cycles),
            "supervisor.miss_streak_max",
            f64::from(sv.miss_streak_max),
            false,
        )?;
        let cb = dr.command_budget_cycles as f64;
        let cap = crate::msg::HORIZON_CAPACITY;
        check(
            "drive.command_budget_cycles",
            cb,
            cb <= cap as f64,
            &format!("an integer in 0..={cap} (the horizon a command carries)"),
        )?;
        let df = dr.deadline_fraction;
        check("drive.deadline_fraction", df, df > 0.0 && df < 1.0, "> 0 and < 1")?;
        positive("drive.torque_limit_nm", dr.torque_limit_nm)?;
        non_negative("drive.damping_nms_per_rad", dr.damping_nms_per_rad)?;
        validate_ethercat(&dr.ethercat, t)?;

        // The processes clamp these to the period; here only their range is checked.
        let st = &self.stack;
        for (key, v) in [
            ("stack.wake_lead_us", st.wake_lead_us),
            ("stack.spin_us", st.spin_us),
            ("stack.drive_spin_us", st.drive_spin_us),
            ("stack.prediction_wait_us", st.prediction_wait_us),
        ] {
            check(key, v, (0.0..=1e6).contains(&v), ">= 0 and <= 1e6 us")?;
        }
        let pr = &st.priority;
        for (key, v) in [
            ("stack.priority.drive_io", pr.drive_io),
            ("stack.priority.observer", pr.observer),
            ("stack.priority.controller", pr.controller),
            ("stack.priority.supervisor", pr.supervisor),
            ("stack.priority.launcher", pr.launcher),
        ] {
            check(key, f64::from(v), (1..=99).contains(&v), "an integer in 1..=99")?;
        }
        let cpu = &st.cpu;
        for (key, v) in [
            ("stack.cpu.drive_io", cpu.drive_io),
            ("stack.cpu.observer", cpu.observer),
            ("stack.cpu.controller", cpu.controller),
            ("stack.cpu.supervisor", cpu.supervisor),
        ] {
            check(key, f64::from(v), (-1..=1023).contains(&v), "-1 (any CPU) or a CPU number in 0..=1023")?;
        }

        let sc = &self.scenario;
        let d = sc.duration_s;
        check("scenario.duration_s", d, (0.0..=86_400.0).contains(&d), ">= 0 and <= 86400 s (0 = natural length)")?;
        check("scenario.levels_nm", sc.levels_nm.len() as f64, !sc.levels_nm.is_empty(), "a non-empty list")?;
        for (i, &l) in sc.levels_nm.iter().enumerate() {
            finite(&format!("scenario.levels_nm[{i}]"), l)?;
        }
        positive("scenario.hold_s", sc.hold_s)?;
        non_negative("scenario.prefilter_rad_s", sc.prefilter_rad_s)?;
        finite("scenario.offset_nm", sc.offset_nm)?;
        finite("scenario.amplitude_nm", sc.amplitude_nm)?;
        non_negative("scenario.onset_s", sc.onset_s)?;
        positive("scenario.chirp_f0_hz", sc.chirp_f0_hz)?;
        below_nyquist("scenario.chirp_f1_hz", sc.chirp_f1_hz, t)?;
        ordered("scenario.chirp_f0_hz", sc.chirp_f0_hz, "scenario.chirp_f1_hz", sc.chirp_f1_hz, false)?;
        positive("scenario.chirp_sweep_s", sc.chirp_sweep_s)?;
        Ok(())
    }
}

fn validate_ethercat(e: &EthercatConfig, period_s: f64) -> Result<(), ConfigError> {
    let interface_ok = !e.interface.is_empty() && e.interface.len() < 16 && !e.interface.contains(['/', ' ']);
    if !interface_ok {
        return Err(ConfigError::OutOfRange {
            key: "drive.ethercat.interface".into(),
            value: format!("{:?}", e.interface),
            allowed: "an interface name of 1 to 15 characters without '/' or spaces".into(),
        });
    }
    let r = e.rated_torque_nm;
    check("drive.ethercat.rated_torque_nm", r, r != 0.0, "finite and non-zero (negative flips the sign)")?;
    let mt = f64::from(e.max_torque_permille);
    check("drive.ethercat.max_torque_permille", mt, (1.0..=32767.0).contains(&mt), "an integer in 1..=32767")?;
    for (key, v) in [
        ("drive.ethercat.motor_counts_per_rev", e.motor_counts_per_rev),
        ("drive.ethercat.velocity_units_per_rad_s", e.velocity_units_per_rad_s),
        ("drive.ethercat.link_counts_per_rev", e.link_counts_per_rev),
    ] {
        check(key, v, v != 0.0, "finite and non-zero (negative flips the sign)")?;
    }
    let rx = f64::from(e.rx_pdo_index);
    check("drive.ethercat.rx_pdo_index", rx, (5632.0..=6143.0).contains(&rx), "0x1600..=0x17FF")?;
    let tx = f64::from(e.tx_pdo_index);
    check("drive.ethercat.tx_pdo_index", tx, (6656.0..=7167.0).contains(&tx), "0x1A00..=0x1BFF")?;
    let li = f64::from(e.link_encoder_index);
    check("drive.ethercat.link_encoder_index", li, li >= 8192.0, "0x2000..=0xFFFF (a manufacturer or profile object)")?;
    below_nyquist("drive.ethercat.link_velocity_filter_hz", e.link_velocity_filter_hz, period_s)?;
    let b = e.bring_up_timeout_s;
    check("drive.ethercat.bring_up_timeout_s", b, b > 0.0 && b <= 60.0, "> 0 and <= 60 s")?;
    let x = e.exchange_timeout_fraction;
    check("drive.ethercat.exchange_timeout_fraction", x, x > 0.0 && x < 1.0, "> 0 and < 1 (of the period)")?;
    let q = f64::from(e.quick_stop_after_cycles);
    check("drive.ethercat.quick_stop_after_cycles", q, q <= 100_000.0, "an integer in 0..=100000")
}

fn validate_model(prefix: &str, m: &NominalModel) -> Result<(), ConfigError> {
    positive(&format!("{prefix}.m1_kgm2"), m.m1_kgm2)?;
    positive(&format!("{prefix}.m2_kgm2"), m.m2_kgm2)?;
    positive(&format!("{prefix}.k_nm_per_rad"), m.k_nm_per_rad)?;
    non_negative(&format!("{prefix}.b1_nms_per_rad"), m.b1_nms_per_rad)?;
    non_negative(&format!("{prefix}.b2_nms_per_rad"), m.b2_nms_per_rad)
}

fn check(key: &str, value: f64, ok: bool, allowed: &str) -> Result<(), ConfigError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange { key: key.into(), value: value.to_string(), allowed: allowed.into() })
    }
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    check(key, v, true, "finite")
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    check(key, v, v > 0.0, "finite and > 0")
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    check(key, v, v >= 0.0, "finite and >= 0")
}

fn below_nyquist(key: &str, v: f64, period_s: f64) -> Result<(), ConfigError> {
    let nyquist = 0.5 / period_s;
    check(key, v, v >= 0.0 && v < nyquist, &format!(">= 0 and < {nyquist} Hz (Nyquist)"))
}

fn ordered(low: &str, lv: f64, high: &str, hv: f64, allow_equal: bool) -> Result<(), ConfigError> {
    if lv < hv || (allow_equal && lv == hv) {
        Ok(())
    } else {
        Err(ConfigError::Order { low: low.into(), low_value: lv, high: high.into(), high_value: hv })
    }
}

/// Both finite, and `low < high`.
fn finite_ordered(low: &str, lv: f64, high: &str, hv: f64) -> Result<(), ConfigError> {
    finite(low, lv)?;
    finite(high, hv)?;
    ordered(low, lv, high, hv, false)
}

fn parse_table(text: &str) -> Result<toml::Table, ConfigError> {
    text.parse::<toml::Table>().map_err(|e| {
        let line = e.span().map(|s| text[..s.start.min(text.len())].lines().count().max(1));
        let msg = e.message().trim().replace('\n', " ");
        ConfigError::Parse(match line {
            Some(l) => format!("line {l}: {msg}"),
            None => msg,
        })
    })
}

/// Deep-merge `over` into `base` (tables merge, everything else replaces).
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn apply_set(table: &mut toml::Table, assignment: &str) -> Result<(), ConfigError> {
    let err = |reason: &str| ConfigError::Set { assignment: assignment.into(), reason: reason.into() };
    let (key, raw) = assignment.split_once('=').ok_or_else(|| err("expected key=value"))?;
    let key = key.trim();
    let raw = raw.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(err("the key is empty"));
    }
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.into()),
    };
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or_default();
    let mut node = table;
    let mut path = String::new();
    for p in parts {
        path = if path.is_empty() { p.to_string() } else { format!("{path}.{p}") };
        node = match node.get_mut(p) {
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(err(&format!("`{path}` is not a table"))),
            None => return Err(err(&format!("unknown key `{path}`"))),
        };
    }
    match node.get(last) {
        Some(toml::Value::Table(_)) => Err(err(&format!("`{key}` is a table; set one of its keys"))),
        Some(_) => {
            node.insert(last.to_string(), value);
            Ok(())
        }
        None => Err(err(&format!("unknown key `{key}`"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_defaults_are_valid_and_match_the_paper() {
        let c = Config::default();
        assert_eq!(c.nominal, NominalModel::default());
        assert_eq!(c.plant.model, NominalModel::default());
        assert_eq!(c.timing.sample_period_s, 0.0005);
        assert_eq!(c.controller.poles_rad_s, [-75.0, -75.0, -100.0, -100.0]);
    }

    #[test]
    fn at_rate_keeps_the_timing_in_seconds() {
        let c = Config::default();
        // At its own rate it changes nothing.
        assert_eq!(c.with_sets(&c.at_rate(2000.0)).unwrap().to_toml(), c.to_toml());
        let fast = c.with_sets(&c.at_rate(4000.0)).unwrap();
        assert_eq!(fast.timing.sample_period_s, 0.00025);
        assert_eq!(fast.supervisor.lease_cycles, 2 * c.supervisor.lease_cycles);
        assert_eq!(fast.supervisor.drive_io_budget_cycles, 2 * c.supervisor.drive_io_budget_cycles);
        assert_eq!(fast.stack.spin_us, c.stack.spin_us / 2.0);
        // The command budget cannot exceed the horizon a command carries.
        assert_eq!(fast.drive.command_budget_cycles, crate::msg::HORIZON_CAPACITY as u32);
        let slow = c.with_sets(&c.at_rate(1000.0)).unwrap();
        assert_eq!(slow.drive.command_budget_cycles, c.drive.command_budget_cycles / 2);
        assert!(c.with_sets(&c.at_rate(8000.0)).is_ok(), "valid at 8 kHz too");
    }

    #[test]
    fn the_ethercat_table_is_validated_key_by_key() {
        let c = Config::load(
            Some("[drive]\nbackend = \"ethercat\"\n[drive.ethercat]\ninterface = \"enp3s0\"\nlink_encoder_index = 0x2010"),
            &[],
        )
        .unwrap();
        assert_eq!(c.drive.backend, DriveBackend::Ethercat);
        assert_eq!((c.drive.ethercat.interface.as_str(), c.drive.ethercat.link_encoder_index), ("enp3s0", 0x2010));
        for (set, key) in [
            ("drive.ethercat.rated_torque_nm=0", "drive.ethercat.rated_torque_nm"),
            ("drive.ethercat.interface=\"\"", "drive.ethercat.interface"),
            ("drive.ethercat.interface=\"a/b\"", "drive.ethercat.interface"),
            ("drive.ethercat.rx_pdo_index=0x1A00", "drive.ethercat.rx_pdo_index"),
            ("drive.ethercat.tx_pdo_index=0x1600", "drive.ethercat.tx_pdo_index"),
            ("drive.ethercat.link_encoder_index=0x1000", "drive.ethercat.link_encoder_index"),
            ("drive.ethercat.exchange_timeout_fraction=1.0", "drive.ethercat.exchange_timeout_fraction"),
            ("drive.ethercat.motor_counts_per_rev=0", "drive.ethercat.motor_counts_per_rev"),
            ("drive.ethercat.max_torque_permille=0", "drive.ethercat.max_torque_permille"),
            ("drive.ethercat.bring_up_timeout_s=0", "drive.ethercat.bring_up_timeout_s"),
            ("drive.ethercat.link_velocity_filter_hz=5000", "drive.ethercat.link_velocity_filter_hz"),
            ("drive.backend=\"can\"", "drive.backend"),
            ("drive.ethercat.interfce=\"x\"", "drive.ethercat.interfce"),
        ] {
            let e = Config::load(None, &[set.into()]).unwrap_err().to_string();
            assert!(e.contains(key), "{set}: {e}");
        }
    }

    #[test]
    fn sets_override_and_are_validated() {
        let c = Config::load(None, &["observer.bandwidth_rad_s=100".into(), "controller.kind=pid".into()]).unwrap();
        assert_eq!(c.observer.bandwidth_rad_s, 100.0);
        assert_eq!(c.controller.kind, ControllerKind::Pid);
        let e = Config::load(None, &["observer.bandwidth_rad_s=0".into()]).unwrap_err();
        assert!(e.to_string().contains("observer.bandwidth_rad_s"), "{e}");
        let e = Config::load(None, &["observer.bandwdth_rad_s=5".into()]).unwrap_err();
        assert!(e.to_string().contains("unknown key `observer.bandwdth_rad_s`"), "{e}");
        let e = Config::load(None, &["plant.model.m2_kgm2=abc".into()]).unwrap_err();
        assert!(e.to_string().contains("plant.model.m2_kgm2"), "{e}");
        let e = Config::load(None, &["plant.model.m2_kgm2=nan".into()]).unwrap_err();
        assert!(e.to_string().contains("plant.model.m2_kgm2"), "{e}");
    }

    #[test]
    fn user_files_are_partial_and_strict() {
        let c = Config::load(Some("[plant.model]\nm2_kgm2 = 6e-6\n"), &[]).unwrap();
        assert_eq!(c.plant.model.m2_kgm2, 6e-6);
        assert_eq!(c.nominal.m2_kgm2, 4e-6);
        let e = Config::load(Some("[plant]\nfoo = 1\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("foo"), "{e}");
        let e = Config::load(Some("[plant\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
        let e = Config::load(Some("[plant.environment]\nmetal_q2_rad = -1.0\n"), &[]).unwrap_err();
        assert!(matches!(e, ConfigError::Order { .. }), "{e}");
    }

    #[test]
    fn round_trip_through_toml() {
        let c = Config::default();
        assert_eq!(Config::load(Some(&c.to_toml()), &[]).unwrap(), c);
    }
}
