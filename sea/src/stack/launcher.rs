//! `sea up`: start the stack (supervisor, observer, controller, drive-io)
//! with one command, record every message, restart the processes the
//! restart policy names when they die, stop everything cleanly on Ctrl-C,
//! SIGTERM or when the run's duration is over, and remove the stack's
//! shared-memory files.
//!
//! A process that dies without a restart policy is left dead: the safety
//! layer (heartbeat, staleness, drive-io's fallback) handles it, and the
//! record shows what happened.

use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use anyhow::Context;
use sea_core::config::Robot;
use sea_core::msg::{Axes, Role, SafetyMsg, StatusMsg};
use sea_core::Config;
use sea_ipc::process::ClockMode;
use sea_ipc::services::{file_prefix, Receiver, Stack};
use sea_ipc::stop::StopFlag;

use super::{role_name, signal};
use crate::record::Recorder;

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
    /// The `sea` executable each role re-executes ([`this_exe`] from the
    /// command; the tests pass Cargo's `CARGO_BIN_EXE_sea`).
    pub exe: PathBuf,
    /// Restart these processes when they die.
    pub restart: Vec<Role>,
    /// Skip the one-second preflight (`sea doctor`) before a realtime stack starts.
    pub skip_doctor: bool,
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

/// The executable every role runs (`sea node ROLE`, `sea tui`): this one.
pub fn this_exe() -> anyhow::Result<PathBuf> {
    std::env::current_exe().context("finding the sea executable (/proc/self/exe)")
}

/// Where a process logs while the dashboard owns the terminal.
pub fn log_file(prefix: &str, role: Role) -> PathBuf {
    std::env::temp_dir().join(format!("sea-{prefix}-{}.log", role.name()))
}

/// Stop the processes: drive-io first (the clock: its last state says the
/// run ends, and every state it published still gets its answers), then the
/// others; SIGTERM, then SIGKILL after `grace`.
fn terminate(processes: &mut [Process], grace: Duration) {
    let (clock, others): (Vec<_>, Vec<_>) = processes.iter_mut().partition(|p| p.role == Role::DriveIo);
    stop_all(clock, grace);
    std::thread::sleep(Duration::from_millis(20));
    stop_all(others, grace);
}

fn stop_all(mut processes: Vec<&mut Process>, grace: Duration) {
    for p in processes.iter_mut().filter(|p| p.exit.is_none()) {
        signal(p.child.id(), libc::SIGTERM);
    }
    let until = Instant::now() + grace;
    for p in processes.iter_mut() {
        while p.exit.is_none() {
            match p.child.try_wait() {
                Ok(Some(s)) => p.exit = s.code().or(Some(-1)),
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(5)),
                _ => {
                    let _ = p.child.kill();
                    p.exit = p.child.wait().ok().and_then(|s| s.code()).or(Some(-9));
                }
            }
        }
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

/// One process the launcher started.
struct Process {
    role: Role,
    child: Child,
    /// Its exit status once reaped (-N: signal N).
    exit: Option<i32>,
}

/// `sea up`'s launcher: starts every role as its own process of the one
/// `sea` executable, records, restarts by policy, and stops them in order.
pub struct Launcher<'a> {
    opts: UpOptions,
    config: &'a Config,
    stack: Stack,
    recorder: Option<Recorder>,
    status_rx: Receiver<StatusMsg>,
    statuses: Vec<StatusMsg>,
    /// The heartbeats (for the status line of `--no-tui`), and the newest of axis 0.
    safety_rx: Option<Receiver<Axes<SafetyMsg>>>,
    safety: Option<SafetyMsg>,
    processes: Vec<Process>,
    restarts: Vec<(Role, Option<i32>)>,
    dashboard: Option<Child>,
    clock_started: Option<Instant>,
    /// Cycles drive-io runs (0: until stopped).
    cycles: u64,
}

impl<'a> Launcher<'a> {
    /// Join the stack, open the record, start the roles (drive-io, the clock,
    /// once the others report ready) and the dashboard.
    pub fn start(opts: &UpOptions, robot: &'a Robot) -> anyhow::Result<Self> {
        let config = &robot.axes[0].config;
        // Real-time scheduling only matters on the wall clock; lockstep runs as fast as it can.
        let realtime = opts.realtime_setup && opts.clock == ClockMode::Realtime;
        let opts = UpOptions { realtime_setup: realtime, ..opts.clone() };
        if opts.clock == ClockMode::Realtime && !opts.skip_doctor {
            preflight(config, realtime);
        }
        if realtime {
            // The recorder must keep up with the stack, below it in priority.
            let request =
                sea_ipc::rt::RtRequest { fifo_priority: Some(config.stack.priority.launcher), ..Default::default() };
            for line in sea_ipc::rt::apply(&request).lines {
                if line.starts_with("not") {
                    say(&format!("sea up: {line}"));
                }
            }
        }
        let stack = Stack::join(&opts.prefix, "launcher")?;
        let recorder = match &opts.record {
            Some(path) => Some(Recorder::open(&stack, path, &opts.prefix, opts.clock, robot)?),
            None => None,
        };
        let status_rx: Receiver<StatusMsg> = stack.receiver(64)?;
        let status_line = !opts.headless && !opts.dashboard();
        let safety_rx = if status_line { Some(stack.receiver(4)?) } else { None };
        let cycles = opts.duration_s.map(|d| (d / config.timing.sample_period_s).round() as u64).unwrap_or(0);
        let mut launcher = Self {
            opts,
            config,
            stack,
            recorder,
            status_rx,
            statuses: Vec::new(),
            safety_rx,
            safety: None,
            processes: Vec::new(),
            restarts: Vec::new(),
            dashboard: None,
            clock_started: None,
            cycles,
        };
        for role in ROLES {
            if role == Role::DriveIo {
                launcher.wait_ready(Duration::from_secs(10))?;
                launcher.clock_started = Some(Instant::now());
            }
            match launcher.role_command(role, cycles).spawn() {
                Ok(child) => launcher.processes.push(Process { role, child, exit: None }),
                Err(e) => {
                    terminate(&mut launcher.processes, Duration::from_secs(2));
                    return Err(e).with_context(|| format!("starting {}", role.name()));
                }
            }
        }
        if launcher.opts.dashboard() {
            // Its own process on this terminal; closing it leaves the stack running.
            let mut cmd = launcher.sea_command("tui", &["tui"]);
            cmd.arg("--prefix").arg(&launcher.opts.prefix).arg("--log").arg(log_file(&launcher.opts.prefix, Role::Tui));
            launcher.config_args(&mut cmd);
            launcher.dashboard = Some(cmd.spawn().context("starting the dashboard")?);
        }
        Ok(launcher)
    }

    /// Supervise until the duration ends, drive-io finishes, everything is dead or `stop` is set; then stop in order.
    pub fn run(mut self, stop: &StopFlag) -> anyhow::Result<UpOutcome> {
        // A safety net for a dead clock: stop a while after the duration is over.
        let wall_limit = self.opts.duration_s.map(|d| Duration::from_secs_f64(d + 2.0));
        let mut last_print = Instant::now();
        loop {
            self.collect()?;
            if self.watch_dashboard() {
                // Ctrl-C in the dashboard: stop every process, as Ctrl-C does on a terminal.
                stop.request();
            }
            if !self.opts.headless && self.dashboard.is_none() && last_print.elapsed() >= Duration::from_secs(1) {
                last_print = Instant::now();
                print_status(&self.statuses, self.safety.as_ref());
            }
            let drive_done = self.reap(stop);
            let over = wall_limit.zip(self.clock_started).is_some_and(|(l, t)| t.elapsed() > l);
            let all_dead = self.processes.iter().all(|p| p.exit.is_some());
            if stop.requested() || drive_done || over || all_dead {
                break;
            }
            std::thread::sleep(Duration::from_millis(if self.recorder.is_some() { 1 } else { 20 }));
        }
        self.shut_down()
    }

    /// `sea ARGS...` with the process name `sea-NAME` (argv\[0\], as `ps` shows it).
    fn sea_command(&self, name: &str, args: &[&str]) -> Command {
        let mut cmd = Command::new(&self.opts.exe);
        std::os::unix::process::CommandExt::arg0(&mut cmd, format!("sea-{name}"));
        cmd.args(args);
        cmd
    }

    /// The config file and overrides every process gets.
    fn config_args(&self, cmd: &mut Command) {
        if let Some(f) = &self.opts.config_file {
            cmd.arg("--config").arg(f);
        }
        for s in &self.opts.sets {
            cmd.arg("--set").arg(s);
        }
    }

    /// `sea node ROLE ...` for `role`; drive-io runs `cycles` cycles (0: until stopped).
    fn role_command(&self, role: Role, cycles: u64) -> Command {
        let mut cmd = self.sea_command(role.name(), &["node", role.name()]);
        cmd.arg("--prefix").arg(&self.opts.prefix);
        if self.opts.dashboard() {
            // The dashboard owns the terminal: every process logs to a file.
            cmd.arg("--log").arg(log_file(&self.opts.prefix, role));
        }
        cmd.arg("--clock").arg(self.opts.clock.name());
        self.config_args(&mut cmd);
        if self.opts.realtime_setup {
            // `[stack.priority]` and `[stack.cpu]` (see config/default.toml).
            let prio = self.config.stack.priority.of(role);
            if prio > 0 {
                cmd.arg("--rt-priority").arg(prio.to_string()).arg("--lock-memory");
            }
            if let Some(cpu) = self.config.stack.cpu.of(role) {
                cmd.arg("--cpu").arg(cpu.to_string());
            }
        }
        if role == Role::DriveIo {
            cmd.arg("--cycles").arg(cycles.to_string());
        }
        cmd
    }

    /// Wait (bounded) until every role but drive-io reports ready (all ports open).
    fn wait_ready(&mut self, timeout: Duration) -> anyhow::Result<()> {
        let until = Instant::now() + timeout;
        let mut ready: Vec<u32> = Vec::new();
        while Instant::now() < until {
            while let Some(s) = self.status_rx.try_next()? {
                ready.push(s.role);
                self.note_status(s);
            }
            if ROLES.iter().filter(|r| **r != Role::DriveIo).all(|r| ready.contains(&(*r as u32))) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(())
    }

    fn note_status(&mut self, s: StatusMsg) {
        self.statuses.retain(|o| o.role != s.role);
        self.statuses.push(s);
    }

    /// Record what arrived and keep the newest status of each role.
    fn collect(&mut self) -> anyhow::Result<()> {
        if let Some(r) = self.recorder.as_mut() {
            r.drain()?;
        }
        while let Some(s) = self.status_rx.try_next()? {
            self.note_status(s);
        }
        if let Some(rx) = &self.safety_rx {
            while let Some(h) = rx.try_next()? {
                self.safety = h.get(0).copied();
            }
        }
        Ok(())
    }

    /// Notice the dashboard's end; true if it ended on Ctrl-C (stop the stack).
    fn watch_dashboard(&mut self) -> bool {
        let Some(d) = self.dashboard.as_mut() else { return false };
        let Ok(Some(status)) = d.try_wait() else { return false };
        self.dashboard = None;
        if status.code() == Some(crate::cli::tui::STOP_STACK_EXIT_CODE) {
            say("dashboard: Ctrl-C, stopping the stack");
            return true;
        }
        say(&format!(
            "dashboard closed; the stack keeps running (reopen: sea tui --prefix {}; Ctrl-C stops; logs: {})",
            self.opts.prefix,
            log_file(&self.opts.prefix, Role::Supervisor)
                .with_file_name(format!("sea-{}-*.log", self.opts.prefix))
                .display()
        ));
        false
    }

    /// Reap the processes that ended and restart those the policy names; true once drive-io finished its run.
    fn reap(&mut self, stop: &StopFlag) -> bool {
        let mut drive_done = false;
        let quiet = self.dashboard.is_some();
        for i in 0..self.processes.len() {
            let p = &mut self.processes[i];
            if p.exit.is_some() {
                continue;
            }
            let Ok(Some(s)) = p.child.try_wait() else { continue };
            let code = s.code().or_else(|| std::os::unix::process::ExitStatusExt::signal(&s).map(|sig| -sig));
            let role = p.role;
            if code != Some(0) {
                // A death: remove its stale iceoryx2 resources now, here, off every cycle.
                let _ = self.stack.live_nodes();
            }
            let finished = role == Role::DriveIo && code == Some(0);
            if finished || stop.requested() || !self.opts.restart.contains(&role) {
                if !quiet {
                    say(&format!("sea up: {} exited ({})", role.name(), describe(code)));
                }
                self.processes[i].exit = Some(code.unwrap_or(-1));
                drive_done |= finished;
                continue;
            }
            // Restart policy: start it again; a restarted drive-io runs the rest of the duration.
            let left = match (self.clock_started, self.cycles) {
                (Some(t), c) if c > 0 => {
                    c.saturating_sub((t.elapsed().as_secs_f64() / self.config.timing.sample_period_s) as u64).max(1)
                }
                _ => 0,
            };
            if !quiet {
                say(&format!("sea up: {} died ({}), restarting", role.name(), describe(code)));
            }
            self.restarts.push((role, code));
            match self.role_command(role, left).spawn() {
                Ok(c) => self.processes[i].child = c,
                Err(e) => {
                    say(&format!("sea up: restarting {} failed: {e:#}", role.name()));
                    self.processes[i].exit = Some(code.unwrap_or(-1));
                }
            }
        }
        drive_done
    }

    /// Let the last messages arrive, close the dashboard, stop the roles in order, flush the record, remove the stack's files.
    fn shut_down(mut self) -> anyhow::Result<UpOutcome> {
        std::thread::sleep(Duration::from_millis(50));
        if let Some(r) = self.recorder.as_mut() {
            r.drain()?;
        }
        if let Some(mut d) = self.dashboard.take() {
            signal(d.id(), libc::SIGTERM);
            let until = Instant::now() + Duration::from_secs(2);
            while Instant::now() < until && matches!(d.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = d.kill();
            let _ = d.wait();
        }
        terminate(&mut self.processes, Duration::from_secs(3));
        let frames = match self.recorder.as_mut() {
            Some(r) => {
                r.finish()?;
                r.frames
            }
            None => 0,
        };
        let exits = self.processes.iter().map(|p| (p.role, p.exit)).collect();
        let (restarts, prefix) = (std::mem::take(&mut self.restarts), self.opts.prefix.clone());
        drop(self);
        remove_stack_files(&prefix);
        Ok(UpOutcome { exits, restarts, frames })
    }
}

/// Run the stack until its duration ends or `stop` is set.
pub fn up(opts: &UpOptions, config: &Config, stop: &StopFlag) -> anyhow::Result<UpOutcome> {
    up_robot(opts, &Robot::one(config.clone()), stop)
}

/// Run the stack of every axis of `robot` until its duration ends or `stop` is set.
pub fn up_robot(opts: &UpOptions, robot: &Robot, stop: &StopFlag) -> anyhow::Result<UpOutcome> {
    Launcher::start(opts, robot)?.run(stop)
}

/// An exit code for humans: `-N` is death by signal N.
fn describe(code: Option<i32>) -> String {
    match code {
        Some(c) if c < 0 => format!("signal {}", -c),
        Some(c) => format!("status {c}"),
        None => "unknown status".into(),
    }
}

/// One line on stderr, or nothing if it cannot be written (the terminal
/// closed: SIGHUP, and the orderly stop must still run to its end).
fn say(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// The one-second preflight before a realtime stack starts: one line when a
/// budget is at risk on this machine (`sea doctor` for the whole report).
fn preflight(config: &Config, realtime: bool) {
    let report = crate::host::doctor::run(config, 1.0, realtime);
    let worst = report.at_risk().next().cloned();
    if let Some(worst) = worst {
        let steal = report.steal_pct.map_or(String::new(), |s| format!(", CPU steal {s:.0} %"));
        say(&format!(
            "sea up: preflight (1 s{steal}): {} (`sea doctor --duration 60` for more; --skip-doctor skips this)",
            worst.text
        ));
    }
}

/// The safety state for the status line: ARMING, ENABLED or TRIPPED with its text.
fn safety_text(h: &SafetyMsg) -> String {
    if h.flags & sea_core::msg::SAFETY_FLAG_ARMING != 0 {
        format!("ARMING: {}", h.text.as_string())
    } else if h.enable == 1 {
        "ENABLED".into()
    } else {
        format!("TRIPPED (code {}): {}", h.trip_code, h.text.as_string())
    }
}

fn print_status(statuses: &[StatusMsg], safety: Option<&SafetyMsg>) {
    let mut line = match safety {
        Some(h) => format!("{} | ", safety_text(h)),
        None => String::new(),
    };
    for s in statuses {
        let role = role_name(s.role);
        line.push_str(&format!(
            "{role}: {} cycles, {} misses, p99 {:.0} us | ",
            s.cycles,
            s.misses,
            s.latency_ns[1] as f64 / 1e3
        ));
    }
    use std::io::Write;
    let _ = writeln!(std::io::stdout(), "{}", line.trim_end_matches(" | "));
}
