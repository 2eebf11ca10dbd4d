//! Command-line interface of `sea` (clap). Bad input of any kind — a flag, a
//! config file, a `--set` — ends with one line on stderr and exit code 2.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use sea_core::msg::Role;
use sea_core::{Config, ConfigError};

/// Robust force control of series elastic actuators.
#[derive(Debug, Parser)]
#[command(name = "sea", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The `sea` subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the state-feedback gain K for a pole set.
    Gains(GainsArgs),
    /// Run one closed loop in process and write trace.csv, summary.json and figures.
    Sim(SimArgs),
    /// Tune the baselines by grid search (see README) and print or write their gains.
    Tune(TuneArgs),
    /// Run a set of experiments and write a report.
    Experiment(ExperimentArgs),
    /// Benchmarks (timing; results belong in the README, never in tests).
    Bench(BenchArgs),
    /// Start the whole stack (observer, controller, drive-io on the simulated plant).
    Up(UpArgs),
    /// Convert a record to trace.csv (the columns of `sea sim`).
    Export(ExportArgs),
    /// Trip the supervisor of a running stack (latched until `sea reset`).
    Estop(OperatorArgs),
    /// Ask the supervisor of a running stack to clear its trip (refused while a condition holds).
    Reset(OperatorArgs),
    /// Send a parameter request to a running stack (DOb bandwidth, poles) and print the answers.
    Param(ParamArgs),
    /// Open the dashboard on a running stack (close and reopen it at will).
    Tui(TuiArgs),
    /// Run the software EtherCAT drive (CiA 402, simulated plant) on a network interface (root or CAP_NET_RAW).
    EthercatDevice(EthercatDeviceArgs),
}

/// `sea ethercat-device`.
#[derive(Debug, Args)]
pub struct EthercatDeviceArgs {
    /// Network interface to answer EtherCAT frames on.
    #[arg(long, value_name = "IF")]
    pub interface: String,
    /// Drop every n-th frame (no reply).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub drop_every: u32,
    /// Answer every n-th process-data frame with a wrong working counter.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub wkc_error_every: u32,
    /// Raise a drive fault after this many process-data exchanges.
    #[arg(long, value_name = "N")]
    pub drive_fault_after: Option<u64>,
    /// The fault's cause goes away after this many more exchanges (default: it stays).
    #[arg(long, value_name = "N")]
    pub drive_fault_for: Option<u64>,
    /// Error code (0x603F) of that drive fault.
    #[arg(long, value_name = "CODE", default_value = "0x2310", value_parser = parse_u16)]
    pub drive_fault_code: u16,
    /// SCHED_FIFO priority (0 = the default scheduler).
    #[arg(long, value_name = "P", default_value_t = 0)]
    pub rt_priority: i32,
    /// Config file and overrides (the plant, the period and `[drive.ethercat]`).
    #[command(flatten)]
    pub config: ConfigArgs,
}

fn parse_u16(s: &str) -> Result<u16, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u16::from_str_radix(hex, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?}: {e} (a number 0..=65535, decimal or 0x hex)"))
}

/// `sea tui`.
#[derive(Debug, Args)]
pub struct TuiArgs {
    /// Stack prefix.
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// The config the stack runs (for the limits the dashboard checks typed values against).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// `sea estop`, `sea reset`.
#[derive(Debug, Args)]
pub struct OperatorArgs {
    /// Stack prefix.
    #[arg(long, default_value = "default")]
    pub prefix: String,
}

/// `sea param`.
#[derive(Debug, Args)]
pub struct ParamArgs {
    /// Stack prefix.
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// DOb bandwidth g, rad/s (default: from the config).
    #[arg(long, allow_hyphen_values = true)]
    pub dob_bandwidth: Option<f64>,
    /// Closed-loop poles, rad/s, e.g. `--poles=-75,-75,-100,-100` (default: from the config).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub poles: Option<Vec<f64>>,
    /// The config the defaults come from (a request is always the full set).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// `sea up`.
#[derive(Debug, Args)]
pub struct UpArgs {
    /// Stack prefix (several stacks with different prefixes never meet).
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// Cycle clock: realtime (wall clock) or lockstep (deterministic).
    #[arg(long, value_enum, default_value = "realtime")]
    pub clock: sea_ipc::process::ClockMode,
    /// No dashboard and no status line (scripted runs).
    #[arg(long)]
    pub headless: bool,
    /// A status line per second instead of the dashboard.
    #[arg(long)]
    pub no_tui: bool,
    /// Stop after this many seconds of cycles (default: until Ctrl-C).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Record every message to this file.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Do not ask for SCHED_FIFO priorities and locked memory.
    #[arg(long)]
    pub no_rt: bool,
    /// Restart this process when it dies (repeatable; `all` for every one).
    #[arg(long, value_enum, value_name = "PROCESS")]
    pub restart: Vec<RestartPolicy>,
    /// drive-io's backend (sets `drive.backend`): the simulated plant or an EtherCAT drive.
    #[arg(long, value_enum, value_name = "BACKEND")]
    pub backend: Option<Backend>,
    /// The EtherCAT interface (sets `drive.ethercat.interface`).
    #[arg(long, value_name = "IF")]
    pub interface: Option<String>,
    /// Config file and overrides (passed to every process).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// drive-io's backend on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The simulated plant.
    Sim,
    /// A CiA 402 drive on EtherCAT (`[drive.ethercat]`).
    Ethercat,
}

impl UpArgs {
    /// The config overrides the flags stand for, after `--set`'s own.
    pub fn sets(&self) -> Vec<String> {
        let mut sets = self.config.sets.clone();
        if let Some(b) = self.backend {
            let backend = match b {
                Backend::Sim => sea_core::config::DriveBackend::Sim,
                Backend::Ethercat => sea_core::config::DriveBackend::Ethercat,
            };
            sets.push(format!("drive.backend={}", toml_value(backend.name())));
        }
        if let Some(i) = &self.interface {
            sets.push(format!("drive.ethercat.interface={}", toml_value(i.as_str())));
        }
        sets
    }
}

/// A process `sea up --restart` may name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RestartPolicy {
    /// The cycle owner.
    DriveIo,
    /// The disturbance observer.
    Observer,
    /// The force controller.
    Controller,
    /// The safety supervisor.
    Supervisor,
    /// Every process.
    All,
}

impl RestartPolicy {
    /// The roles it names.
    pub fn roles(self) -> Vec<Role> {
        match self {
            Self::DriveIo => vec![Role::DriveIo],
            Self::Observer => vec![Role::Observer],
            Self::Controller => vec![Role::Controller],
            Self::Supervisor => vec![Role::Supervisor],
            Self::All => crate::up::ROLES.to_vec(),
        }
    }
}

/// `sea export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The record file.
    pub record: PathBuf,
    /// Write trace.csv here.
    #[arg(long, value_name = "OUT")]
    pub csv: PathBuf,
}

/// `sea bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to time.
    #[command(subcommand)]
    pub which: BenchKind,
    /// Print one JSON object instead of a table.
    #[arg(long, global = true)]
    pub json: bool,
}

/// The benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchKind {
    /// Observer update and controller step, ns per call.
    Core {
        /// Loop settings (controller, g, ...).
        #[command(flatten)]
        run: LoopArgs,
    },
    /// Round trip over iceoryx2 (event-driven and polling) and a Unix socket pair.
    Ipc {
        /// Round trips per transport.
        #[arg(long, default_value_t = 20_000)]
        samples: u64,
    },
    /// The real stack in realtime mode: latency per hop and end to end, misses, jitter, CPU.
    Pipeline {
        /// Cycle rate, Hz; budgets (`_cycles`) and waits (`stack.*_us`) keep their timing in seconds.
        #[arg(long, default_value_t = 2000.0)]
        rate: f64,
        /// Run length, s.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Do not ask for SCHED_FIFO and locked memory.
        #[arg(long)]
        no_rt: bool,
        /// Config file and overrides.
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// The same scenario in-process and on the realtime stack: RMS force error of each, ratio, safe-state periods and causes.
    Tracking {
        /// Scenario: steps, sine-1hz, sine-5hz, chirp.
        #[arg(long, default_value = "steps")]
        scenario: String,
        /// Run length, s.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        /// Do not ask for SCHED_FIFO and locked memory.
        #[arg(long)]
        no_rt: bool,
        /// Config file and overrides.
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// SIGKILL every process many times during a realtime run (restart, reset): detection, safe state, recovery, kick.
    Faults {
        /// Kills per process.
        #[arg(long, default_value_t = 20)]
        kills: usize,
        /// Seed of the random kill instants.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Do not ask for SCHED_FIFO and locked memory.
        #[arg(long)]
        no_rt: bool,
        /// Config overrides (e.g. `--set supervisor.observer_loss="continue"`).
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// The dashboard's frame time (messages folded in + full draw, off screen).
    Dashboard {
        /// Terminal columns.
        #[arg(long, default_value_t = 120)]
        cols: u16,
        /// Terminal rows.
        #[arg(long, default_value_t = 40)]
        rows: u16,
    },
    /// The whole in-process closed loop with plant substeps: real-time factor.
    Sim {
        /// Loop settings (scenario, substeps, ...).
        #[command(flatten)]
        run: LoopArgs,
    },
}

/// `sea experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Which experiment set.
    #[command(subcommand)]
    pub which: ExperimentKind,
}

/// The experiment sets.
#[derive(Debug, Subcommand)]
pub enum ExperimentKind {
    /// Every experiment of CONTROL.md section 5: regulation, tracking, robustness, baselines.
    Paper {
        /// Output directory (report.md, results.json, figures).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Config file and overrides (the base every case starts from).
        #[command(flatten)]
        config: ConfigArgs,
    },
}

/// `sea tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// Baseline to tune: pid, cascade, vdob or all.
    #[arg(long, default_value = "all", value_name = "NAME")]
    pub controller: String,
    /// Points per axis of the coarse grid.
    #[arg(long, default_value_t = 7, value_parser = clap::value_parser!(u32).range(3..=20))]
    pub points: u32,
    /// Write the gains to this file (normally config/baselines.toml) instead of printing them.
    #[arg(long, value_name = "FILE")]
    pub write: Option<PathBuf>,
    /// Config file and overrides (the plant the baselines are tuned on).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Config file and overrides shared by every subcommand.
#[derive(Debug, Args, Clone, Default)]
pub struct ConfigArgs {
    /// A TOML file whose keys override the built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. `--set plant.model.m2_kgm2=6e-6` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// `sea gains`.
#[derive(Debug, Args)]
pub struct GainsArgs {
    /// Closed-loop poles, rad/s, e.g. `--poles=-75,-75,-100,-100` (default: from the config).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub poles: Option<Vec<f64>>,
    /// Design on the zero-order-hold model (eig(Φ - Γ K) = exp(p T)) instead of the continuous one.
    #[arg(long)]
    pub discrete: bool,
    /// Config file and overrides.
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Flags of a closed-loop run that map onto config keys.
#[derive(Debug, Args, Clone, Default)]
pub struct LoopArgs {
    /// Force reference: steps, sine-1hz, sine-5hz or chirp (`scenario.name`).
    #[arg(long, value_name = "NAME")]
    pub scenario: Option<String>,
    /// Controller: dfdob, pid, cascade or vdob (`controller.kind`).
    #[arg(long, value_name = "NAME")]
    pub controller: Option<String>,
    /// DOb bandwidth g, rad/s (`observer.bandwidth_rad_s`).
    #[arg(long, value_name = "G", allow_hyphen_values = true)]
    pub dob_bandwidth: Option<f64>,
    /// Closed-loop poles, rad/s (`controller.poles_rad_s`), e.g. `--poles=-120,-120,-125,-125`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub poles: Option<Vec<f64>>,
    /// Simulated time, s (`scenario.duration_s`; default: the scenario's natural length).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Config file and overrides.
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// `sea sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Loop settings.
    #[command(flatten)]
    pub run: LoopArgs,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Input the user got wrong (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

fn toml_value(v: impl Into<toml::Value>) -> String {
    v.into().to_string()
}

fn poles_set(poles: &[f64]) -> String {
    let arr: Vec<toml::Value> = poles.iter().map(|&p| toml::Value::Float(p)).collect();
    format!("controller.poles_rad_s={}", toml_value(arr))
}

impl ConfigArgs {
    /// Load the defaults, the file and the overrides (plus `extra` overrides) into a validated config.
    pub fn load(&self, extra: &[String]) -> anyhow::Result<Config> {
        let text = match &self.config {
            Some(path) => Some(
                std::fs::read_to_string(path)
                    .map_err(|e| UsageError(format!("cannot read config file {}: {e}", path.display())))?,
            ),
            None => None,
        };
        let mut sets = self.sets.clone();
        sets.extend_from_slice(extra);
        Config::load(text.as_deref(), &sets).map_err(|e| match (&self.config, e) {
            (Some(path), ConfigError::Parse(m)) => UsageError(format!("config file {}: {m}", path.display())).into(),
            (_, e) => anyhow::Error::new(e),
        })
    }
}

impl LoopArgs {
    /// The config these flags describe.
    pub fn load(&self) -> anyhow::Result<Config> {
        let mut extra = Vec::new();
        if let Some(s) = &self.scenario {
            extra.push(format!("scenario.name={}", toml_value(s.as_str())));
        }
        if let Some(c) = &self.controller {
            extra.push(format!("controller.kind={}", toml_value(c.as_str())));
        }
        if let Some(g) = self.dob_bandwidth {
            extra.push(format!("observer.bandwidth_rad_s={}", toml_value(g)));
        }
        if let Some(p) = &self.poles {
            extra.push(poles_set(p));
        }
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(UsageError(format!("--duration {d}: must be a finite number of seconds > 0")).into());
            }
            extra.push(format!("scenario.duration_s={}", toml_value(d)));
        }
        self.config.load(&extra)
    }
}

/// Format a gain vector as `K = [k1, k2, k3, k4]`.
pub fn format_gains(k: &nalgebra::RowVector4<f64>) -> String {
    format!("K = [{:.6e}, {:.6e}, {:.6e}, {:.6e}]", k[0], k[1], k[2], k[3])
}

fn gains(args: &GainsArgs) -> anyhow::Result<()> {
    let extra: Vec<String> = args.poles.iter().map(|p| poles_set(p)).collect();
    let config = args.config.load(&extra)?;
    let poles = config.controller.poles_rad_s;
    let k = if args.discrete {
        sea_core::poles::discrete_gains(&config.nominal, &poles, config.timing.sample_period_s)?
    } else {
        sea_core::poles::continuous_gains(&config.nominal, &poles)?
    };
    println!("{}", format_gains(&k));
    Ok(())
}

fn sim(args: &SimArgs) -> anyhow::Result<()> {
    let config = args.run.load()?;
    let run = crate::run::run(&config)?;
    crate::run::write_run(&args.out, &config, &run).with_context(|| format!("writing {}", args.out.display()))?;
    let m = &run.summary.metrics;
    if let Some(t) = &run.summary.trip {
        println!("supervisor tripped at t = {:.4} s: {} (safe state from then on)", t.t_s, t.reason);
    }
    println!(
        "{} / {}: rms error {:.4} mN m, max error {:.4} mN m, u noise {:.4} mN m -> {}",
        run.summary.controller,
        run.summary.scenario,
        m.rms_error_nm * 1e3,
        m.max_error_nm * 1e3,
        m.u_noise_rms_nm * 1e3,
        args.out.display()
    );
    Ok(())
}

fn up(args: &UpArgs) -> anyhow::Result<()> {
    let sets = args.sets();
    let config = ConfigArgs { config: args.config.config.clone(), sets: sets.clone() }.load(&[])?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(UsageError(format!("--duration {d}: must be a finite number of seconds > 0")).into());
        }
    }
    let stop = sea_ipc::stop::StopFlag::install()?;
    let opts = crate::up::UpOptions {
        prefix: args.prefix.clone(),
        clock: args.clock,
        headless: args.headless,
        no_tui: args.no_tui,
        duration_s: args.duration,
        record: args.record.clone(),
        config_file: args.config.config.clone(),
        sets,
        realtime_setup: !args.no_rt,
        bin_dir: None,
        restart: args.restart.iter().flat_map(|r| r.roles()).collect(),
    };
    let outcome = crate::up::up(&opts, &config, &stop)?;
    for (role, code) in &outcome.exits {
        if *code != Some(0) {
            eprintln!("{} exited with {:?}", role.name(), code);
        }
    }
    if let Some(path) = &args.record {
        println!("{} frames -> {}", outcome.frames, path.display());
    }
    if outcome.clean() {
        Ok(())
    } else {
        anyhow::bail!("a process of the stack did not exit cleanly")
    }
}

/// How long `sea estop|reset|param` wait for an answer.
const ANSWER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

fn operator(args: &OperatorArgs, action: sea_core::msg::OperatorAction) -> anyhow::Result<()> {
    let mut op = crate::operator::Operator::connect(&args.prefix, &format!("operator{}", std::process::id()))?;
    match op.request(action, ANSWER_TIMEOUT)? {
        crate::operator::Answer::Done(h) => {
            let state =
                if h.enable == 1 { "torque enabled".to_string() } else { format!("tripped: {}", h.text.as_string()) };
            println!("{action:?} done at cycle {}: {state}", h.seq);
            Ok(())
        }
        crate::operator::Answer::Refused(why) => anyhow::bail!("{action:?} refused: {why}"),
    }
}

fn dashboard(args: &TuiArgs) -> anyhow::Result<()> {
    // Refuse a bad config here, with one line, before the terminal is taken over.
    args.config.load(&[])?;
    let dir = crate::up::binaries(None)?;
    let mut cmd = std::process::Command::new(dir.join(Role::Tui.name()));
    cmd.arg("--prefix").arg(&args.prefix);
    if let Some(f) = &args.config.config {
        cmd.arg("--config").arg(f);
    }
    for s in &args.config.sets {
        cmd.arg("--set").arg(s);
    }
    let status = cmd.status().context("starting the dashboard")?;
    if status.success() {
        Ok(())
    } else {
        anyhow::bail!("the dashboard exited with {status}")
    }
}

fn param(args: &ParamArgs) -> anyhow::Result<()> {
    let config = args.config.load(&[])?;
    let poles = match &args.poles {
        Some(p) if p.len() == 4 => [p[0], p[1], p[2], p[3]],
        Some(p) => return Err(UsageError(format!("--poles: 4 values needed, got {}", p.len())).into()),
        None => config.controller.poles_rad_s,
    };
    let request = sea_core::msg::ParamsMsg {
        dob_bandwidth_rad_s: args.dob_bandwidth.unwrap_or(config.observer.bandwidth_rad_s),
        poles_rad_s: poles,
        ..sea_core::msg::ParamsMsg::from_config(&config)
    };
    let mut op = crate::operator::Operator::connect(&args.prefix, &format!("operator{}", std::process::id()))?;
    let acks = op.params(request, ANSWER_TIMEOUT)?;
    let mut refused = false;
    for a in &acks {
        let who = crate::export::role_name(a.role);
        if a.accepted == 1 {
            println!(
                "{who}: applied at cycle {} (g = {} rad/s, poles {:?})",
                a.seq, a.dob_bandwidth_rad_s, a.poles_rad_s
            );
        } else {
            refused = true;
            println!("{who}: refused: {}", a.text.as_string());
        }
    }
    if refused {
        anyhow::bail!("the request was refused; nothing changed");
    }
    Ok(())
}

fn export(args: &ExportArgs) -> anyhow::Result<()> {
    let record = crate::record::read(&args.record).with_context(|| format!("reading {}", args.record.display()))?;
    let ex = crate::export::export(&record)?;
    for s in crate::export::last_statuses(&record) {
        eprintln!(
            "{}: {} cycles, {} misses, latency p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
            crate::export::role_name(s.role),
            s.cycles,
            s.misses,
            s.latency_ns[0] as f64 / 1e3,
            s.latency_ns[1] as f64 / 1e3,
            s.latency_ns[2] as f64 / 1e3,
            s.latency_ns[3] as f64 / 1e3
        );
    }
    let p = &ex.periods;
    eprintln!(
        "drive-io periods: {} normal, {} on the horizon, {} start-up, {} in the safe state after start-up",
        p.normal, p.horizon, p.startup, p.safe
    );
    for (cause, n) in &p.safe_causes {
        eprintln!("  {n} periods in the safe state: {cause}");
    }
    let file = std::fs::File::create(&args.csv).with_context(|| format!("creating {}", args.csv.display()))?;
    crate::trace::write_csv(std::io::BufWriter::new(file), &ex.samples)?;
    println!(
        "{} cycles -> {}{}{}",
        ex.samples.len(),
        args.csv.display(),
        if ex.missing.is_empty() {
            String::new()
        } else {
            let [s, e, c] = ex.missing_by_kind;
            let first: Vec<String> = ex.missing.iter().take(8).map(|k| k.to_string()).collect();
            format!(
                ", {} cycles incomplete (missing {s} states, {e} predictions, {c} commands; cycles {}{})",
                ex.missing.len(),
                first.join(" "),
                if ex.missing.len() > 8 { " ..." } else { "" }
            )
        },
        if record.torn { ", the record ends in a torn frame" } else { "" }
    );
    Ok(())
}

fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    match &args.which {
        BenchKind::Core { run } => {
            let b = crate::bench::core(&run.load()?, 15)?;
            if args.json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                println!(
                    "machine: {cpu}, {} threads",
                    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
                );
                println!(
                    "observer update          {:8.1} ns (median of {} batches of {})",
                    b.observer_ns, b.batches, b.steps_per_batch
                );
                println!("controller step (dfdob)  {:8.1} ns", b.controller_ns);
                println!("observer + controller    {:8.1} ns", b.observer_plus_controller_ns);
            }
        }
        BenchKind::Pipeline { rate, duration, no_rt, config } => {
            if !(rate.is_finite() && *rate >= 10.0 && *rate <= 50_000.0) {
                return Err(UsageError(format!("--rate {rate}: must be between 10 and 50000 Hz")).into());
            }
            if !(duration.is_finite() && *duration > 0.0) {
                return Err(UsageError(format!("--duration {duration}: must be > 0 s")).into());
            }
            let base = config.load(&[])?;
            let p = crate::bench_pipeline::pipeline(&base, &config.sets, *rate, *duration, !no_rt)?;
            if args.json {
                println!("{}", serde_json::to_string(&p)?);
            } else {
                let f = &p.floor;
                println!("machine: {cpu}; {} Hz, {} cycles", p.rate_hz, p.cycles);
                println!(
                    "floor ({} bare FIFO timer(s), {} wake-ups each) lateness us: p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}; late (> {:.0} us) {:.2e} of cycles; stalls {:?}",
                    f.threads, f.cycles, f.late_us[0], f.late_us[1], f.late_us[2], f.late_us[3], f.deadline_us, f.late_fraction, f.stalls
                );
                println!(
                    "end to end (state -> command) us: p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1} (p99 {:.2}x, p99.9 {:.2}x the floor)",
                    p.e2e_p50_us, p.e2e_p99_us, p.e2e_p999_us, p.e2e_max_us, p.e2e_p99_to_floor, p.e2e_p999_to_floor
                );
                println!(
                    "misses {} ({:.2e}, {:.2}x the floor's late fraction); commands without a complete estimate {:.2e}; periods on the horizon {}, in the safe state {}",
                    p.misses, p.miss_rate, p.misses_to_floor, p.estimate_late_fraction, p.horizon_periods, p.safe_periods
                );
                println!("drive-io wake-up lateness us (p50, p99, p99.9, max): {:?}", p.drive_late_us);
                println!("observer: state k -> prediction k+1 us (p50, p99, p99.9, max): {:?}", p.observer_hop_us);
                println!("CPU % of one core: {:?}, total {:.1}", p.cpu_percent, p.cpu_percent_total);
                println!("RMS force error {:.4} mN m", p.rms_error_nm * 1e3);
            }
        }
        BenchKind::Tracking { scenario, duration, no_rt, config } => {
            if !(duration.is_finite() && *duration > 0.0 && *duration <= 3600.0) {
                return Err(UsageError(format!("--duration {duration}: must be > 0 and <= 3600 s")).into());
            }
            let base = config.load(&[format!("scenario.name={}", toml_value(scenario.as_str()))])?;
            let t = crate::bench_tracking::tracking(&base, *duration, !no_rt)?;
            if args.json {
                println!("{}", serde_json::to_string(&t)?);
            } else {
                println!("machine: {cpu}; {} for {} s, {} cycles", t.scenario, t.duration_s, t.cycles);
                println!(
                    "RMS force error: in-process {:.4} mN m, realtime stack {:.4} mN m: {:.2}x",
                    t.in_process_rms_nm * 1e3,
                    t.realtime_rms_nm * 1e3,
                    t.rms_ratio
                );
                println!(
                    "safe-state periods {} (start-up {}), on the horizon {}, misses {}, commands without a complete estimate {:.2e}",
                    t.safe_periods, t.startup_periods, t.horizon_periods, t.misses, t.estimate_late_fraction
                );
                println!(
                    "longest spell without a command {} cycles, longest gap between heartbeats {:.1} ms",
                    t.longest_command_gap, t.longest_heartbeat_gap_ms
                );
                for (role, (ms, stalls)) in &t.lateness {
                    println!("  {role}: woke at worst {ms:.1} ms late, {stalls} stalls (more than a period late)");
                }
                for (cause, n) in &t.safe_causes {
                    println!("  {n} periods: {cause}");
                }
                for trip in &t.trips {
                    println!("  trip: {trip}");
                }
            }
        }
        BenchKind::Ipc { samples } => {
            let rows = crate::bench_ipc::ipc(*samples)?;
            if args.json {
                println!("{}", serde_json::to_string(&rows)?);
            } else {
                println!("machine: {cpu}; round trip, µs");
                for r in rows {
                    println!(
                        "{:32} n={:6} p50 {:7.1} p99 {:7.1} p99.9 {:7.1} max {:8.1}",
                        r.transport, r.samples, r.p50_us, r.p99_us, r.p999_us, r.max_us
                    );
                }
            }
        }
        BenchKind::Faults { kills, seed, no_rt, config } => {
            if config.config.is_some() {
                return Err(UsageError("bench faults takes --set overrides only".into()).into());
            }
            config.load(&[])?;
            let mut rows = Vec::new();
            for role in [Role::Controller, Role::Supervisor, Role::Observer, Role::DriveIo] {
                rows.push(crate::bench_faults::role(role, *kills, &config.sets, *seed, !no_rt)?);
            }
            if args.json {
                println!("{}", serde_json::to_string(&rows)?);
            } else {
                println!("machine: {cpu}; {kills} kills per process (cycles of 0.5 ms; min / median / max)");
                let f = |s: &Option<crate::bench_faults::Spread>, scale: f64| {
                    s.map_or("-".to_string(), |s| {
                        format!("{:.1} / {:.1} / {:.1}", s.min * scale, s.median * scale, s.max * scale)
                    })
                };
                for r in rows {
                    println!(
                        "{:10} analysed {}/{} | detect {} | safe {} | max |u| after kill {:.2} mN m | |u| at resume mN m {} | recovery ms {} | outage ms {} | kick mN m {} | error growth mN m {} | lost {} | commands without state {}",
                        r.role,
                        r.analysed,
                        r.kills,
                        f(&r.detect_cycles, 1.0),
                        f(&r.safe_cycles, 1.0),
                        r.max_torque_after_kill_nm * 1e3,
                        f(&r.max_torque_resume_nm, 1e3),
                        f(&r.recovery_ms, 1.0),
                        f(&r.outage_ms, 1.0),
                        f(&r.kick_nm, 1e3),
                        f(&r.error_growth_nm, 1e3),
                        r.lost_messages,
                        r.commands_without_state
                    );
                    if !r.lost.is_empty() {
                        println!("{:10} lost: {:?}", "", r.lost);
                    }
                    if !r.trips_between_kills.is_empty() {
                        println!("{:10} trips between kills (reset before the next): {:?}", "", r.trips_between_kills);
                    }
                }
            }
        }
        BenchKind::Dashboard { cols, rows } => {
            let b = crate::bench::dashboard(*cols, *rows, 300)?;
            if args.json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                println!(
                    "machine: {cpu}; dashboard {}x{}: {:.2} ms per frame (median of 300, max {:.2}): {:.0} fps possible on one core (it runs at {})",
                    b.size.0, b.size.1, b.frame_ms, b.max_frame_ms, b.fps_possible, tui::run::FPS
                );
            }
        }
        BenchKind::Sim { run } => {
            let b = crate::bench::sim(&run.load()?, 15)?;
            if args.json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                println!("machine: {cpu}");
                println!(
                    "closed loop: {:.1} s simulated in {:.4} s wall (median of 15): {:.0}x real time (best {:.0}x), {:.0} ns per sample ({} RK4 substeps)",
                    b.simulated_s, b.wall_s, b.realtime_factor, b.realtime_factor_best, b.ns_per_sample, b.substeps
                );
            }
        }
    }
    Ok(())
}

fn experiment_paper(out: &std::path::Path, config: &ConfigArgs) -> anyhow::Result<()> {
    let base = config.load(&[])?;
    let results = crate::experiment::paper(&base, out)?;
    println!("{} runs -> {}", results.runs.len(), out.join("report.md").display());
    Ok(())
}

fn tune(args: &TuneArgs) -> anyhow::Result<()> {
    use sea_core::config::ControllerKind;
    let kinds: Vec<ControllerKind> = match args.controller.as_str() {
        "all" => vec![ControllerKind::Pid, ControllerKind::Cascade, ControllerKind::Vdob],
        "pid" => vec![ControllerKind::Pid],
        "cascade" => vec![ControllerKind::Cascade],
        "vdob" => vec![ControllerKind::Vdob],
        other => return Err(UsageError(format!("--controller {other}: expected pid, cascade, vdob or all")).into()),
    };
    let base = args.config.load(&[])?;
    let mut tuned = Vec::new();
    for kind in kinds {
        let start = std::time::Instant::now();
        let t = crate::tune::tune(&base, kind, args.points as usize)?;
        eprintln!(
            "{}: objective {:.4} after {} candidates in {:.1} s",
            kind.name(),
            t.objective,
            t.evaluated,
            start.elapsed().as_secs_f64()
        );
        tuned.push(t);
    }
    let text = crate::tune::baselines_toml(&base, &tuned);
    match &args.write {
        Some(path) => std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}

/// Whether an error is the user's input (exit 2) rather than a failure (exit 1).
fn is_usage(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<UsageError>() || c.is::<ConfigError>() || c.is::<sea_core::ModelError>())
}

/// Parse, run, and map every outcome to an exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            // One line: clap's first paragraph names the problem (usage and hints follow).
            let text = e.render().to_string();
            let first: Vec<&str> = text.lines().take_while(|l| !l.trim().is_empty()).map(str::trim).collect();
            eprintln!("{}", if first.is_empty() { "error: invalid arguments".to_string() } else { first.join(" ") });
            return ExitCode::from(2);
        }
    };
    init_tracing();
    let result = match &cli.command {
        Command::Gains(a) => gains(a),
        Command::Sim(a) => sim(a),
        Command::Tune(a) => tune(a),
        Command::Experiment(ExperimentArgs { which: ExperimentKind::Paper { out, config } }) => {
            experiment_paper(out, config)
        }
        Command::Bench(a) => bench(a),
        Command::Up(a) => up(a),
        Command::Export(a) => export(a),
        Command::Estop(a) => operator(a, sea_core::msg::OperatorAction::EStop),
        Command::Reset(a) => operator(a, sea_core::msg::OperatorAction::Reset),
        Command::Param(a) => param(a),
        Command::Tui(a) => dashboard(a),
        Command::EthercatDevice(a) => ethercat_device(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = e.chain().map(|c| c.to_string()).collect::<Vec<_>>().join(": ");
            eprintln!("error: {}", msg.replace('\n', " "));
            ExitCode::from(if is_usage(&e) { 2 } else { 1 })
        }
    }
}

fn ethercat_device(args: &EthercatDeviceArgs) -> anyhow::Result<()> {
    use ethercat_device::device_server::{serve, Schedule};
    use ethercat_device::soft_drive::Faults;
    let config = args.config.load(&[])?;
    if args.rt_priority != 0 {
        let req = sea_ipc::rt::RtRequest { fifo_priority: Some(args.rt_priority), lock_memory: true, cpu: None };
        for line in sea_ipc::rt::apply(&req).lines.iter().filter(|l| l.starts_with("not")) {
            tracing::warn!("{line}");
        }
    }
    let schedule = Schedule {
        faults: Faults { drop_every: args.drop_every, wkc_error_every: args.wkc_error_every, ..Faults::default() },
        drive_fault_after: args.drive_fault_after.map(|n| (n, args.drive_fault_code)),
        drive_fault_for: args.drive_fault_for,
    };
    let stop = sea_ipc::stop::StopFlag::install()?;
    let ready = || eprintln!("software EtherCAT drive listening on {} (Ctrl-C stops)", args.interface);
    let served = serve(&config, &args.interface, &schedule, &stop, ready)?;
    eprintln!(
        "{} frames answered, {} not, {} process-data exchanges",
        served.answered, served.unanswered, served.exchanges
    );
    Ok(())
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("SEA_LOG").unwrap_or_else(|_| "warn".into());
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}
