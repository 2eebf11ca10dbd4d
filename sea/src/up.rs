//! `sea up`: start the stack (supervisor, observer, controller, drive-io)
//! with one command, record every message, restart the processes the
//! restart policy names when they die, stop everything cleanly on Ctrl-C,
//! SIGTERM or when the run's duration is over, and remove the stack's
//! shared-memory files.
//!
//! A process that dies without a restart policy is left dead: the safety
//! layer (heartbeat, staleness, drive-io's fallback) handles it, and the
//! record shows what happened.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use sea_core::config::StackConfig;
use sea_core::msg::{
    AckMsg, CommandMsg, OperatorMsg, ParamsMsg, PredictionMsg, Role, SafetyMsg, SetpointMsg, StateMsg, StatusMsg,
};
use sea_core::Config;
use sea_ipc::process::ClockMode;
use sea_ipc::services::{file_prefix, Receiver, Stack, Topic, MAX_BUFFER};
use sea_ipc::stop::StopFlag;

use crate::record::{Frame, Header, RecordWriter};

/// The processes `sea up` starts, in start order (drive-io last: it owns the clock).
pub const ROLES: [Role; 4] = [Role::Supervisor, Role::Observer, Role::Controller, Role::DriveIo];

/// Options of one `sea up`.
#[derive(Debug, Clone)]
pub struct UpOptions {
    /// Stack prefix.
    pub prefix: String,
    /// Clock mode.
    pub clock: ClockMode,
    /// No dashboard and no live status on the terminal.
    pub headless: bool,
    /// A status line per second instead of the dashboard.
    pub no_tui: bool,
    /// Stop after this simulated/real duration, s.
    pub duration_s: Option<f64>,
    /// Write every message here.
    pub record: Option<PathBuf>,
    /// Config file passed to every process.
    pub config_file: Option<PathBuf>,
    /// `--set` overrides passed to every process.
    pub sets: Vec<String>,
    /// Ask for SCHED_FIFO and locked memory in the processes.
    pub realtime_setup: bool,
    /// Where the process binaries are (default: next to `sea`).
    pub bin_dir: Option<PathBuf>,
    /// Restart these processes when they die.
    pub restart: Vec<Role>,
}

impl UpOptions {
    /// Whether the dashboard runs on this terminal.
    pub fn dashboard(&self) -> bool {
        !(self.headless || self.no_tui)
    }
}

/// How a `sea up` ended.
#[derive(Debug, Clone)]
pub struct UpOutcome {
    /// Exit status per process (the last instance of each).
    pub exits: Vec<(Role, Option<i32>)>,
    /// Processes that died and were restarted, with their exit status (-9: killed).
    pub restarts: Vec<(Role, Option<i32>)>,
    /// Frames written to the record.
    pub frames: u64,
}

impl UpOutcome {
    /// Every process exited with status 0.
    pub fn clean(&self) -> bool {
        self.exits.iter().all(|(_, c)| *c == Some(0))
    }
}

/// The directory holding the process binaries, building them first when
/// `sea` runs from a source checkout (so one command works on a fresh clone).
pub fn binaries(explicit: Option<&Path>) -> anyhow::Result<PathBuf> {
    binaries_built(explicit, false)
}

/// [`binaries`], but with `always` the checkout's processes are rebuilt even
/// when present (a no-op when fresh; the tests never run stale binaries).
pub fn binaries_built(explicit: Option<&Path>, always: bool) -> anyhow::Result<PathBuf> {
    let dir = match explicit.map(Path::to_path_buf).or_else(|| std::env::var_os("SEA_BIN_DIR").map(PathBuf::from)) {
        Some(d) => d,
        None => std::env::current_exe()?.parent().context("sea has no parent directory")?.to_path_buf(),
    };
    let missing = |d: &Path| ROLES.iter().chain(&[Role::Tui]).any(|r| !d.join(r.name()).exists());
    if always || missing(&dir) {
        let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        if workspace.join("Cargo.toml").exists() {
            let release = dir.file_name().is_some_and(|n| n == "release");
            let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
            cmd.current_dir(&workspace);
            if always {
                // For the tests: the feature set of `cargo test --workspace`
                // (tests selected, dev-dependencies on), so the processes reuse
                // everything that build compiled instead of building it again.
                cmd.args(["build", "--workspace", "--bins", "--tests"]);
            } else {
                cmd.args([
                    "build",
                    "-p",
                    "drive-io",
                    "-p",
                    "observer",
                    "-p",
                    "controller",
                    "-p",
                    "supervisor",
                    "-p",
                    "tui",
                ]);
            }
            if release {
                cmd.arg("--release");
            }
            if !always {
                eprintln!("building the stack's processes ({})", if release { "release" } else { "debug" });
            }
            let status = cmd.status().context("running cargo to build the processes")?;
            if !status.success() {
                bail!("building the processes failed ({status})");
            }
        }
    }
    if missing(&dir) {
        bail!(
            "the process binaries (drive-io, observer, controller, supervisor, tui) are not in {}; build the workspace first",
            dir.display()
        );
    }
    Ok(dir)
}

struct Recorder {
    writer: RecordWriter,
    state: Receiver<StateMsg>,
    prediction: Receiver<PredictionMsg>,
    command: Receiver<CommandMsg>,
    params: Receiver<ParamsMsg>,
    status: Receiver<StatusMsg>,
    safety: Receiver<SafetyMsg>,
    operator: Receiver<OperatorMsg>,
    setpoint: Receiver<SetpointMsg>,
    ack: Receiver<AckMsg>,
    frames: u64,
}

/// Write every pending message of `rx` as a frame; returns how many.
fn drain_into<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static>(
    rx: &Receiver<T>,
    writer: &mut RecordWriter,
    frame: fn(T) -> Frame,
) -> anyhow::Result<u64> {
    let mut n = 0;
    while let Some(m) = rx.try_next()? {
        writer.frame(&frame(m))?;
        n += 1;
    }
    Ok(n)
}

impl Recorder {
    fn drain(&mut self) -> anyhow::Result<()> {
        let w = &mut self.writer;
        self.frames += drain_into(&self.state, w, Frame::State)?
            + drain_into(&self.prediction, w, Frame::Prediction)?
            + drain_into(&self.command, w, Frame::Command)?
            + drain_into(&self.params, w, Frame::Params)?
            + drain_into(&self.status, w, Frame::Status)?
            + drain_into(&self.safety, w, Frame::Safety)?
            + drain_into(&self.operator, w, Frame::Operator)?
            + drain_into(&self.setpoint, w, Frame::Setpoint)?
            + drain_into(&self.ack, w, Frame::Ack)?;
        Ok(())
    }
}

/// Where a process logs while the dashboard owns the terminal.
pub fn log_file(prefix: &str, role: Role) -> PathBuf {
    std::env::temp_dir().join(format!("sea-{prefix}-{}.log", role.name()))
}

fn spawn(dir: &Path, role: Role, opts: &UpOptions, stack: &StackConfig, extra: &[String]) -> anyhow::Result<Child> {
    let mut cmd = Command::new(dir.join(role.name()));
    cmd.arg("--prefix").arg(&opts.prefix);
    if opts.dashboard() {
        // The dashboard owns the terminal: every process logs to a file.
        cmd.arg("--log").arg(log_file(&opts.prefix, role));
    }
    cmd.arg("--clock").arg(match opts.clock {
        ClockMode::Realtime => "realtime",
        ClockMode::Lockstep => "lockstep",
    });
    if let Some(f) = &opts.config_file {
        cmd.arg("--config").arg(f);
    }
    for s in &opts.sets {
        cmd.arg("--set").arg(s);
    }
    if opts.realtime_setup {
        // `[stack.priority]` and `[stack.cpu]` (see config/default.toml).
        let (prio, cpu) = match role {
            Role::DriveIo => (stack.priority.drive_io, stack.cpu.drive_io),
            Role::Observer => (stack.priority.observer, stack.cpu.observer),
            Role::Controller => (stack.priority.controller, stack.cpu.controller),
            Role::Supervisor => (stack.priority.supervisor, stack.cpu.supervisor),
            Role::Tui => (0, -1),
        };
        if prio > 0 {
            cmd.arg("--rt-priority").arg(prio.to_string()).arg("--lock-memory");
        }
        if cpu >= 0 {
            cmd.arg("--cpu").arg(cpu.to_string());
        }
    }
    cmd.args(extra);
    cmd.spawn().with_context(|| format!("starting {}", role.name()))
}

/// Stop the processes: drive-io first (the clock: its last state says the
/// run ends, and every state it published still gets its answers), then the
/// others; SIGTERM, then SIGKILL after `grace`.
fn terminate(children: &mut [(Role, Child, Option<i32>)], grace: Duration) {
    let (clock, others): (Vec<_>, Vec<_>) = children.iter_mut().partition(|(r, _, _)| *r == Role::DriveIo);
    stop_all(clock, grace);
    std::thread::sleep(Duration::from_millis(20));
    stop_all(others, grace);
}

fn stop_all(children: Vec<&mut (Role, Child, Option<i32>)>, grace: Duration) {
    let mut children = children;
    for (_, child, exit) in children.iter_mut() {
        if exit.is_none() {
            signal(child.id(), libc::SIGTERM);
        }
    }
    let until = Instant::now() + grace;
    for (_, child, exit) in children.iter_mut() {
        while exit.is_none() {
            match child.try_wait() {
                Ok(Some(s)) => *exit = s.code().or(Some(-1)),
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(5)),
                _ => {
                    let _ = child.kill();
                    *exit = child.wait().ok().and_then(|s| s.code()).or(Some(-9));
                }
            }
        }
    }
}

#[allow(unsafe_code)]
fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill() only sends a signal to a child we started and have not reaped.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// Remove the files iceoryx2 leaves for a stack (its global-management segment
/// persists by design); call only when no process of the stack runs.
pub fn remove_stack_files(prefix: &str) {
    let p = file_prefix(prefix);
    for dir in ["/dev/shm", "/tmp/iceoryx2", "/tmp/iceoryx2/services", "/tmp/iceoryx2/nodes"] {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&p) {
                    let path = e.path();
                    let _ = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
                }
            }
        }
    }
}

/// Run the stack until its duration ends or `stop` is set.
pub fn up(opts: &UpOptions, config: &Config, stop: &StopFlag) -> anyhow::Result<UpOutcome> {
    let dir = binaries(opts.bin_dir.as_deref())?;
    // Real-time scheduling only matters on the wall clock; lockstep runs as fast as it can.
    let realtime = opts.realtime_setup && opts.clock == ClockMode::Realtime;
    let opts = &UpOptions { realtime_setup: realtime, ..opts.clone() };
    if realtime {
        // The recorder must keep up with the stack, below it in priority.
        let request =
            sea_ipc::rt::RtRequest { fifo_priority: Some(config.stack.priority.launcher), ..Default::default() };
        for line in sea_ipc::rt::apply(&request).lines {
            if line.starts_with("not") {
                eprintln!("sea up: {line}");
            }
        }
    }
    let stack = Stack::join(&opts.prefix, "launcher")?;
    let mut recorder = match &opts.record {
        Some(path) => {
            let header = Header {
                contract_version: sea_core::msg::CONTRACT_VERSION,
                prefix: opts.prefix.clone(),
                clock: format!("{:?}", opts.clock).to_lowercase(),
                config_toml: config.to_toml(),
            };
            Some(Recorder {
                writer: RecordWriter::create(path, &header).with_context(|| format!("creating {}", path.display()))?,
                state: stack.receiver(Topic::State, MAX_BUFFER)?,
                prediction: stack.receiver(Topic::Prediction, MAX_BUFFER)?,
                command: stack.receiver(Topic::Command, MAX_BUFFER)?,
                params: stack.receiver(Topic::Params, MAX_BUFFER)?,
                status: stack.receiver(Topic::Status, MAX_BUFFER)?,
                safety: stack.receiver(Topic::Safety, MAX_BUFFER)?,
                operator: stack.receiver(Topic::Operator, MAX_BUFFER)?,
                setpoint: stack.receiver(Topic::Setpoint, MAX_BUFFER)?,
                ack: stack.receiver(Topic::Ack, MAX_BUFFER)?,
                frames: 0,
            })
        }
        None => None,
    };
    let status_rx: Receiver<StatusMsg> = stack.receiver(Topic::Status, 64)?;
    let period_s = config.timing.sample_period_s;
    let cycles = opts.duration_s.map(|d| (d / period_s).round() as u64).unwrap_or(0);
    let mut children: Vec<(Role, Child, Option<i32>)> = Vec::new();
    let mut restarts = Vec::new();
    let mut clock_started: Option<Instant> = None;
    let mut statuses: Vec<StatusMsg> = Vec::new();
    for role in ROLES {
        if role == Role::DriveIo {
            // Start the clock only once the others report ready (every port open; bounded wait).
            let until = Instant::now() + Duration::from_secs(10);
            let mut ready: Vec<u32> = Vec::new();
            while Instant::now() < until {
                while let Some(s) = status_rx.try_next()? {
                    ready.push(s.role);
                    statuses.retain(|o| o.role != s.role);
                    statuses.push(s);
                }
                if ROLES.iter().filter(|r| **r != Role::DriveIo).all(|r| ready.contains(&(*r as u32))) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            clock_started = Some(Instant::now());
        }
        match spawn(&dir, role, opts, &config.stack, &role_args(role, cycles)) {
            Ok(c) => children.push((role, c, None)),
            Err(e) => {
                terminate(&mut children, Duration::from_secs(2));
                return Err(e);
            }
        }
    }
    // The dashboard: its own process on this terminal; closing it leaves the stack running.
    let mut dashboard = if !opts.dashboard() {
        None
    } else {
        let mut cmd = Command::new(dir.join(Role::Tui.name()));
        cmd.arg("--prefix").arg(&opts.prefix).arg("--log").arg(log_file(&opts.prefix, Role::Tui));
        if let Some(f) = &opts.config_file {
            cmd.arg("--config").arg(f);
        }
        for s in &opts.sets {
            cmd.arg("--set").arg(s);
        }
        Some(cmd.spawn().context("starting the dashboard")?)
    };
    // A safety net for a dead clock: stop a while after the duration is over.
    let wall_limit = opts.duration_s.map(|d| Duration::from_secs_f64(d + 2.0));
    let mut last_print = Instant::now();
    loop {
        if let Some(r) = recorder.as_mut() {
            r.drain()?;
        }
        while let Some(s) = status_rx.try_next()? {
            statuses.retain(|o| o.role != s.role);
            statuses.push(s);
        }
        if let Some(d) = dashboard.as_mut() {
            if let Ok(Some(_)) = d.try_wait() {
                dashboard = None;
                println!(
                    "dashboard closed; the stack keeps running (reopen: sea tui --prefix {}; Ctrl-C stops; logs: {})",
                    opts.prefix,
                    log_file(&opts.prefix, Role::Supervisor)
                        .with_file_name(format!("sea-{}-*.log", opts.prefix))
                        .display()
                );
            }
        }
        if !opts.headless && dashboard.is_none() && last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            print_status(&statuses);
        }
        let mut drive_done = false;
        for (role, child, exit) in children.iter_mut() {
            if exit.is_some() {
                continue;
            }
            let Ok(Some(s)) = child.try_wait() else { continue };
            let code = s.code().or_else(|| std::os::unix::process::ExitStatusExt::signal(&s).map(|sig| -sig));
            if code != Some(0) {
                // A death: remove its stale iceoryx2 resources now, here, off every cycle.
                let _ = stack.live_nodes();
            }
            let finished = *role == Role::DriveIo && code == Some(0);
            let quiet = dashboard.is_some();
            if finished || stop.requested() || !opts.restart.contains(role) {
                if !quiet {
                    eprintln!("sea up: {} exited ({})", role.name(), describe(code));
                }
                *exit = Some(code.unwrap_or(-1));
                drive_done |= finished;
                continue;
            }
            // Restart policy: start it again; a restarted drive-io runs the rest of the duration.
            let left = match (clock_started, cycles) {
                (Some(t), c) if c > 0 => c.saturating_sub((t.elapsed().as_secs_f64() / period_s) as u64).max(1),
                _ => 0,
            };
            if !quiet {
                eprintln!("sea up: {} died ({}), restarting", role.name(), describe(code));
            }
            restarts.push((*role, code));
            match spawn(&dir, *role, opts, &config.stack, &role_args(*role, left)) {
                Ok(c) => *child = c,
                Err(e) => {
                    eprintln!("sea up: restarting {} failed: {e:#}", role.name());
                    *exit = Some(code.unwrap_or(-1));
                }
            }
        }
        let over = wall_limit.zip(clock_started).is_some_and(|(l, t)| t.elapsed() > l);
        let all_dead = children.iter().all(|(_, _, e)| e.is_some());
        if stop.requested() || drive_done || over || all_dead {
            break;
        }
        std::thread::sleep(Duration::from_millis(if recorder.is_some() { 1 } else { 20 }));
    }
    // Let the last messages arrive, then stop the others.
    std::thread::sleep(Duration::from_millis(50));
    if let Some(r) = recorder.as_mut() {
        r.drain()?;
    }
    if let Some(mut d) = dashboard.take() {
        signal(d.id(), libc::SIGTERM);
        let until = Instant::now() + Duration::from_secs(2);
        while Instant::now() < until && matches!(d.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = d.kill();
        let _ = d.wait();
    }
    terminate(&mut children, Duration::from_secs(3));
    let frames = match recorder.as_mut() {
        Some(r) => {
            r.drain()?;
            r.writer.flush()?;
            r.frames
        }
        None => 0,
    };
    drop(recorder);
    drop(status_rx);
    drop(stack);
    remove_stack_files(&opts.prefix);
    Ok(UpOutcome { exits: children.iter().map(|(r, _, e)| (*r, *e)).collect(), restarts, frames })
}

/// Extra arguments of a role: drive-io gets the number of cycles to run.
fn role_args(role: Role, cycles: u64) -> Vec<String> {
    if role == Role::DriveIo {
        vec!["--cycles".to_string(), cycles.to_string()]
    } else {
        vec![]
    }
}

/// An exit code for humans: `-N` is death by signal N.
fn describe(code: Option<i32>) -> String {
    match code {
        Some(c) if c < 0 => format!("signal {}", -c),
        Some(c) => format!("status {c}"),
        None => "unknown status".into(),
    }
}

fn print_status(statuses: &[StatusMsg]) {
    let mut line = String::new();
    for s in statuses {
        let role = crate::export::role_name(s.role);
        line.push_str(&format!(
            "{role}: {} cycles, {} misses, p99 {:.0} us | ",
            s.cycles,
            s.misses,
            s.latency_ns[1] as f64 / 1e3
        ));
    }
    println!("{}", line.trim_end_matches(" | "));
}
