//! Fault injection against a running stack, and what the record says
//! about it: SIGKILL a process at an instant, let `sea up`'s restart policy
//! start it again, send the operator reset, and measure from the record how
//! many cycles detection and the safe state took, the largest torque after
//! the kill, the recovery time and the force kick. Used by the fault tests
//! and `sea bench faults`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use sea_core::msg::{
    CommandMsg, OperatorAction, PredictionMsg, Role, SafetyMsg, StateMsg, SAFETY_FLAG_DEGRADED, STATE_FLAG_DISABLED,
    STATE_FLAG_END, STATE_FLAG_FALLBACK, STATE_FLAG_SAFE,
};
use sea_core::Config;
use sea_ipc::clock::now_ns;
use sea_ipc::process::ClockMode;
use sea_ipc::stop::StopFlag;
use serde::Serialize;

use super::armed::keep_armed;
use super::host_stall::{host_stall, HostStall};
use super::signal;
use crate::operator::{poll, Answer, Operator};
use crate::record::trips::{trips, TripReport};
use crate::record::{Frame, Record};
use crate::stack::{up, UpOptions, UpOutcome};

/// How a fault session is set up.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// Stack prefix (unique per test).
    pub prefix: String,
    /// Config overrides.
    pub sets: Vec<String>,
    /// Run length, s.
    pub duration_s: f64,
    /// Processes `sea up` restarts.
    pub restart: Vec<Role>,
    /// The `sea` executable the roles run (see `UpOptions::exe` of the launcher).
    pub exe: PathBuf,
    /// SCHED_FIFO and locked memory for the processes.
    pub realtime_setup: bool,
}

/// How a process is faulted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// SIGKILL: it dies (`sea up` restarts it if the policy says so).
    Kill,
    /// SIGSTOP, then SIGCONT after this long: it hangs, then goes on.
    Stop(Duration),
}

/// A fault that was made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kill {
    /// The faulted process.
    pub role: Role,
    /// Its pid.
    pub pid: u32,
    /// What was done to it.
    pub kind: FaultKind,
    /// The newest state seq seen just before the fault.
    pub seq_at_kill: u64,
    /// drive-io runs (restarts) before this fault: which run of the record it is in.
    pub run: usize,
    /// Monotonic instant of the signal, ns.
    pub t_ns: u64,
    /// Monotonic instant of SIGCONT (a stop), ns.
    pub resumed_ns: Option<u64>,
}

/// A running stack under fault injection.
pub struct Session {
    stop: StopFlag,
    up: Option<JoinHandle<anyhow::Result<UpOutcome>>>,
    op: Operator,
    dir: PathBuf,
    record: PathBuf,
    drive_runs: usize,
    /// The config every process runs.
    pub config: Config,
    /// The texts of the explained trips (the host's) reset on the way to a fault.
    pub host_resets: Vec<String>,
}

/// Wait until `f` gives Some (see [`poll`]), or fail naming `what`.
fn until<T>(timeout: Duration, what: &str, f: impl FnMut() -> anyhow::Result<Option<T>>) -> anyhow::Result<T> {
    poll(timeout, f)?.with_context(|| format!("timed out after {timeout:?} waiting for {what}"))
}

impl Session {
    /// Start the stack (recording) and wait until it runs with torque enabled.
    pub fn start(o: &SessionOptions) -> anyhow::Result<Self> {
        let config = Config::load(None, &o.sets)?;
        let dir = std::env::temp_dir().join(format!("sea-faults-{}-{}", std::process::id(), o.prefix));
        std::fs::create_dir_all(&dir)?;
        let record = dir.join("faults.rec");
        let config_file = dir.join("config.toml");
        std::fs::write(&config_file, config.to_toml())?;
        let opts = UpOptions {
            prefix: o.prefix.clone(),
            clock: ClockMode::Realtime,
            headless: true,
            no_tui: true,
            duration_s: Some(o.duration_s),
            record: Some(record.clone()),
            config_file: Some(config_file),
            sets: Vec::new(),
            realtime_setup: o.realtime_setup,
            exe: o.exe.clone(),
            restart: o.restart.clone(),
            skip_doctor: true,
        };
        let stop = StopFlag::manual();
        let (c, s) = (config.clone(), stop.clone());
        let handle = std::thread::spawn(move || up(&opts, &c, &s));
        let op = Operator::connect(&o.prefix, "faults")?;
        let mut session =
            Self { stop, up: Some(handle), op, dir, record, drive_runs: 0, config, host_resets: Vec::new() };
        session.wait_enabled(Duration::from_secs(60))?;
        Ok(session)
    }

    /// Wait until the loop runs with torque enabled (a heartbeat enables and
    /// states flow), resetting a trip on the way only if it is explained
    /// (see [`keep_armed`]); the texts of those are kept in `host_resets`.
    pub fn wait_enabled(&mut self, timeout: Duration) -> anyhow::Result<()> {
        let end = Instant::now() + timeout;
        let reset = keep_armed(&mut self.op, timeout)?;
        self.host_resets.extend(reset);
        let op = &self.op;
        let left = end.saturating_duration_since(Instant::now());
        let running = poll(left, || Ok(op.state(Duration::ZERO)?.filter(|s| s.seq > 100)))?;
        running.map(|_| ()).with_context(|| format!("timed out after {timeout:?} waiting for the stack's states"))
    }

    /// Before a fault: torque on, and kept on for `quiet` since the last
    /// explained trip the host caused was reset (at most 60 s in all).
    pub fn armed(&mut self, quiet: Duration) -> anyhow::Result<()> {
        let end = Instant::now() + Duration::from_secs(60);
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let reset = keep_armed(&mut self.op, left)?;
            if reset.is_empty() {
                return Ok(());
            }
            self.host_resets.extend(reset);
            std::thread::sleep(quiet);
        }
    }

    /// The operator connection.
    pub fn operator(&mut self) -> &mut Operator {
        &mut self.op
    }

    /// SIGKILL `role` now.
    pub fn kill(&mut self, role: Role) -> anyhow::Result<Kill> {
        self.fault(role, FaultKind::Kill)
    }

    /// SIGSTOP `role` now, SIGCONT after `hang`.
    pub fn stop(&mut self, role: Role, hang: Duration) -> anyhow::Result<Kill> {
        self.fault(role, FaultKind::Stop(hang))
    }

    /// Fault `role`, once torque is on (an explained trip of the host's is
    /// reset first, and the stack left to track for half a second after).
    fn fault(&mut self, role: Role, kind: FaultKind) -> anyhow::Result<Kill> {
        self.armed(Duration::from_millis(500))?;
        let op = &mut self.op;
        let pid = until(Duration::from_secs(5), "the process's status", || Ok(op.status_of(role)?.map(|s| s.pid)))?;
        let seq_at_kill = self.op.state(Duration::from_secs(1))?.context("no state")?.seq;
        let t_ns = now_ns();
        let resumed_ns = match kind {
            FaultKind::Kill => {
                signal(pid, libc::SIGKILL);
                None
            }
            FaultKind::Stop(hang) => {
                signal(pid, libc::SIGSTOP);
                std::thread::sleep(hang);
                signal(pid, libc::SIGCONT);
                Some(now_ns())
            }
        };
        let k = Kill { role, pid, kind, seq_at_kill, run: self.drive_runs, t_ns, resumed_ns };
        if role == Role::DriveIo && kind == FaultKind::Kill {
            self.drive_runs += 1;
        }
        Ok(k)
    }

    /// Wait for the restarted instance of a killed process, then reset the
    /// supervisor (repeating until accepted) if it has tripped.
    pub fn recover(&mut self, kill: &Kill, timeout: Duration) -> anyhow::Result<()> {
        let op = &mut self.op;
        if kill.kind == FaultKind::Kill {
            until(timeout, "the restarted process", || {
                Ok(op.status_of(kill.role)?.filter(|s| s.pid != kill.pid && s.pid != 0).map(|_| ()))
            })?;
        }
        // Until every reaction to the fault within the role's budget could have
        // happened, an enabling heartbeat says nothing (a trip may still come;
        // an old one may still be queued from before the fault).
        let settled_ns = kill.t_ns + self.reaction_ns(kill.role);
        std::thread::sleep(Duration::from_nanos(settled_ns.saturating_sub(sea_ipc::clock::now_ns())));
        let end = Instant::now() + timeout;
        loop {
            let fresh = self.op.safety(Duration::from_millis(100))?.filter(|h| h.t_ns > settled_ns);
            if fresh.is_some_and(|h| h.enable == 1) {
                return Ok(());
            }
            // Reset, or arming after a reset: wait for it to arm.
            let arming = fresh.is_some_and(|h| h.flags & sea_core::msg::SAFETY_FLAG_ARMING != 0);
            if arming {
                std::thread::sleep(Duration::from_millis(2));
                continue;
            }
            if let Answer::Done(h) = self.op.request(OperatorAction::Reset, Duration::from_millis(100))? {
                if h.enable == 1 {
                    return Ok(());
                }
            }
            if Instant::now() >= end {
                bail!("the stack did not come back within {timeout:?} after restarting {}", kill.role.name());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// How long after a fault of `role` every reaction of the stack to it
    /// has happened, ns (see [`reaction_cycles`]).
    fn reaction_ns(&self, role: Role) -> u64 {
        reaction_cycles(&self.config, role) * self.config.timing.period_ns()
    }

    /// If the supervisor is tripped now, its reason, after resetting it
    /// (repeating until accepted, at most `timeout`).
    pub fn clear_trip(&mut self, timeout: Duration) -> anyhow::Result<Option<String>> {
        let Some(h) = self.op.safety(Duration::from_millis(100))?.filter(|h| h.enable == 0 && h.trip_code != 0) else {
            return Ok(None);
        };
        let reason = h.text.as_string();
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Answer::Done(_) = self.op.request(OperatorAction::Reset, Duration::from_millis(100))? {
                // Accepted: the stack arms again.
                let left = end.saturating_duration_since(Instant::now());
                let enabled = poll(left, || Ok(self.op.safety(Duration::ZERO)?.filter(|h| h.enable == 1)))?;
                if enabled.is_some() {
                    return Ok(Some(reason));
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        bail!("the trip `{reason}` could not be reset within {timeout:?}")
    }

    /// Stop the stack and read the record.
    pub fn finish(mut self) -> anyhow::Result<(UpOutcome, Record)> {
        self.stop.request();
        let outcome =
            self.up.take().context("already finished")?.join().map_err(|_| anyhow::anyhow!("sea up panicked"))??;
        let record = crate::record::read(&self.record)?;
        let _ = std::fs::remove_dir_all(&self.dir);
        Ok((outcome, record))
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.stop.request();
        if let Some(h) = self.up.take() {
            let _ = h.join();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The messages of one drive-io run (drive-io restarts begin a new one), by seq.
#[derive(Debug, Clone, Default)]
pub struct Run {
    /// States.
    pub states: BTreeMap<u64, StateMsg>,
    /// Predictions, by the cycle they predict.
    pub predictions: BTreeMap<u64, PredictionMsg>,
    /// Commands.
    pub commands: BTreeMap<u64, CommandMsg>,
    /// Heartbeats, in arrival order.
    pub safeties: Vec<SafetyMsg>,
}

/// How many cycles after a fault of `role` every reaction of the stack to
/// it has happened: its budget, the detection (`stale_cycles`), the lease of
/// the last enabling heartbeat, and 10 cycles of slack.
pub fn reaction_cycles(config: &Config, role: Role) -> u64 {
    let s = &config.supervisor;
    u64::from(config.budget_cycles(role).unwrap_or(0)) + u64::from(s.stale_cycles) + u64::from(s.lease_cycles) + 10
}

/// Whether trip `t` is the fault of `role`'s own: the silence (or miss
/// streak) it names, or a restarted supervisor's "started mid-run".
pub fn own_trip(t: &TripReport, role: Role) -> bool {
    t.text.starts_with(role.name()) || (role == Role::Supervisor && t.code == 11)
}

/// Split a record into drive-io runs: a state whose seq does not grow starts
/// a new run. (A lockstep drive-io stopped while it waited for cycle k's
/// inputs sends its end state with cycle k again: that closes the run, it
/// neither starts one nor replaces the state of k.)
pub fn runs(record: &Record) -> Vec<Run> {
    let mut runs = vec![Run::default()];
    let mut last_state: Option<u64> = None;
    for f in &record.frames {
        if let Frame::State(s) = f {
            if s.flags & STATE_FLAG_END != 0 && last_state == Some(s.seq) {
                continue;
            }
            if last_state.is_some_and(|l| s.seq <= l) {
                runs.push(Run::default());
            }
            last_state = Some(s.seq);
        }
        let r = runs.last_mut().expect("one run");
        match f {
            Frame::State(s) => {
                r.states.insert(s.seq, *s);
            }
            Frame::Prediction(e) => {
                r.predictions.insert(e.seq, *e);
            }
            Frame::Command(c) => {
                r.commands.insert(c.seq, *c);
            }
            Frame::Safety(h) => r.safeties.push(*h),
            _ => {}
        }
    }
    // The recorder drains the state topic before the heartbeats, so the
    // supervisor's heartbeats of a silent (dead) drive-io can land after the
    // first states of the next run: they belong to the previous one (they
    // count the silence, or their seq is that run's, beyond the new one's).
    for i in 1..runs.len() {
        let (before, after) = runs.split_at_mut(i);
        let prev = &mut before[i - 1];
        let cur = &mut after[0];
        let first_state = cur.states.keys().next().copied().unwrap_or(0);
        let early = cur.safeties.iter().take_while(|h| h.silent_cycles > 0 || h.seq > first_state + 1).count();
        prev.safeties.extend(cur.safeties.drain(..early));
    }
    runs
}

/// What one kill did, from the record.
#[derive(Debug, Clone, Serialize)]
pub struct KillReport {
    /// The killed process.
    pub role: &'static str,
    /// The last cycle the killed instance published.
    pub last_seq: u64,
    /// Cycles from its last message to the supervisor flagging it (stale bit or trip).
    pub detect_cycles: Option<u64>,
    /// Cycles from its last message to the first period drive-io spent in the
    /// safe state (None: it never went there, e.g. observer loss with `continue`).
    pub safe_cycles: Option<u64>,
    /// Largest |applied torque| from the kill to the recovery, N m.
    pub max_torque_after_kill_nm: f64,
    /// Largest |applied torque| over the 25 ms after torque came back (the
    /// controller damping the ringing the outage left), N m.
    pub max_torque_resume_nm: Option<f64>,
    /// Commands published for a cycle whose state did not exist (drive-io dead), count.
    pub commands_without_state: u64,
    /// From the restarted instance's first message to the first normal period, ms.
    pub recovery_ms: Option<f64>,
    /// From the last message of the killed instance to the first normal period, ms.
    pub outage_ms: Option<f64>,
    /// The force error's largest growth over the 25 ms (about two closed-loop
    /// time constants) after torque came back, beyond the error at that instant, N m.
    pub error_growth_nm: Option<f64>,
    /// The kick: that growth less the amplitude of the force oscillation the
    /// plant was already in over the 10 ms before (the spring rings while
    /// the torque is off; the controller damps it but cannot undo it), N m.
    pub kick_nm: Option<f64>,
    /// The longest stall of another role than the faulted one beyond
    /// `supervisor.stale_cycles`, from 20 cycles before the fault to the end
    /// of every reaction to it: the host's, which the reaction's bounds do
    /// not cover.
    pub host_stall: Option<HostStall>,
    /// Trips in that stretch that are not the fault's own (a host stall
    /// beyond its budget, for instance).
    pub host_trips: Vec<TripReport>,
    /// The longest stall of any role beyond `stale_cycles` over the kick's
    /// window after torque came back (the kick is then the host's too).
    pub kick_host_stall: Option<HostStall>,
    /// Cycles of the survivors' messages missing from the record outside the
    /// outage (within 0.5 s of it).
    pub lost_messages: u64,
    /// Which ones (kind and cycle; the first ten).
    pub lost: Vec<String>,
}

impl KillReport {
    /// Whether the host stalled another role, or tripped, while the stack
    /// reacted to the fault: its timing bounds then say nothing about the fault.
    pub fn disturbed(&self) -> Option<String> {
        match (&self.host_stall, self.host_trips.first()) {
            (_, Some(t)) => Some(format!("a trip of the host's: {}", t.text)),
            (Some(s), None) => Some(format!("a stall of the host's: {s}")),
            (None, None) => None,
        }
    }
}

fn normal(s: &StateMsg) -> bool {
    s.flags & (STATE_FLAG_SAFE | STATE_FLAG_FALLBACK | STATE_FLAG_DISABLED) == 0
}

/// |F_spring - F_des| of cycle k (true spring torque, the command's reference).
fn force_error(run: &Run, k: u64) -> Option<f64> {
    Some((run.states.get(&k)?.truth[4] - run.commands.get(&k)?.f_des[0]).abs())
}

/// The force error's largest growth over the 25 ms from cycle `seq` on,
/// beyond the error at `seq`, N m (a stall within its budget: from its
/// faulted process's last message).
pub fn error_growth_from(run: &Run, seq: u64, config: &Config) -> Option<f64> {
    error_growth(run, seq, (0.025 / config.timing.sample_period_s) as u64)
}

/// Largest error growth over `window` cycles from `p` on, beyond the error at `p`.
fn error_growth(run: &Run, p: u64, window: u64) -> Option<f64> {
    let e0 = force_error(run, p)?;
    Some((p..p + window).filter_map(|k| force_error(run, k)).fold(0.0_f64, |m, e| m.max(e - e0)))
}

/// Half the peak-to-peak true spring torque over the `window` cycles before `p`, N m.
fn oscillation(run: &Run, p: u64, window: u64) -> f64 {
    let f = run.states.range(p.saturating_sub(window)..=p).map(|(_, s)| s.truth[4]);
    let (lo, hi) = f.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if hi >= lo {
        (hi - lo) / 2.0
    } else {
        0.0
    }
}

/// Count the seqs in `lo..hi` missing from `m`, outside the window `[a, b]`.
fn missing_outside<V>(m: &BTreeMap<u64, V>, lo: u64, hi: u64, a: u64, b: u64) -> Vec<u64> {
    (lo..hi).filter(|k| (*k < a || *k > b) && !m.contains_key(k)).collect()
}

/// The last seq of a map whose message was published by `t_ns` (and is at or after `from`).
fn last_before<V>(m: &BTreeMap<u64, V>, from: u64, t_ns: u64, stamp: impl Fn(&V) -> u64) -> Option<u64> {
    m.range(from..).filter(|(_, v)| stamp(v) <= t_ns).map(|(k, _)| *k).next_back()
}

/// Analyse one fault: cycles are counted from the faulted process's last
/// message before the fault; messages it publishes late, after a stop
/// (answers to states that queued meanwhile), are not "back": torque is
/// back at the first normal period after it answers on time again.
pub fn analyse(runs: &[Run], kill: &Kill, config: &Config) -> anyhow::Result<KillReport> {
    let period_ms = config.timing.sample_period_s * 1e3;
    let period_ns = config.timing.period_ns();
    let run = runs.get(kill.run).context("the fault's run is not in the record")?;
    // The run's messages before the fault instant (`until` below) are the candidates.
    let from = 0;
    let heartbeats: BTreeMap<u64, SafetyMsg> =
        run.safeties.iter().filter(|h| h.silent_cycles == 0).map(|h| (h.seq, *h)).collect();
    // The signal takes effect within microseconds of `kill.t_ns`: what the
    // process published within a period after it was still before it.
    let until = kill.t_ns + period_ns;
    let last_seq = match kill.role {
        Role::DriveIo => last_before(&run.states, from, until, |s| s.t_ns),
        Role::Observer => last_before(&run.predictions, from, until, |p| p.t_ns),
        Role::Controller => last_before(&run.commands, from, until, |c| c.t_ns),
        Role::Supervisor => last_before(&heartbeats, from, until, |h| h.t_ns),
        Role::Tui => None,
    }
    .context("the faulted process's last message is not in the record")?;
    // The host's doing from shortly before the fault to the end of every reaction to it.
    let stale_ns = u64::from(config.supervisor.stale_cycles) * period_ns;
    let (lo, hi) = (last_seq.saturating_sub(20), last_seq + reaction_cycles(config, kill.role));
    let stall_of_host = host_stall(run, lo, hi, Some(kill.role), stale_ns, period_ns);
    let host_trips: Vec<TripReport> = trips(&run.safeties, config.timing.sample_period_s)
        .into_iter()
        .filter(|t| t.seq >= lo && t.seq <= hi && !own_trip(t, kill.role))
        .collect();
    // Messages published in their own cycle (before the next state is due).
    let on_time = |seq: u64, t_ns: u64| run.states.get(&seq).is_some_and(|s| t_ns < s.t_ns + period_ns);
    let bit = kill.role.bit();
    let detect_cycles = match kill.role {
        // Nobody watches the watchdog; drive-io's own reaction is the safe state.
        Role::Supervisor => None,
        // drive-io is judged by the wall clock: the heartbeats count its silence.
        Role::DriveIo => run
            .safeties
            .iter()
            .find(|h| h.t_ns >= kill.t_ns && h.silent_cycles > 0 && h.stale_roles & bit != 0)
            .map(|h| u64::from(h.silent_cycles)),
        _ => run
            .safeties
            .iter()
            .find(|h| h.seq > last_seq && (h.stale_roles & bit != 0 || h.enable == 0))
            .map(|h| h.seq - last_seq),
    };
    let resumed_ns = kill.resumed_ns.unwrap_or(kill.t_ns);
    // The run torque comes back in (a killed drive-io: the next run), and the
    // first cycle the faulted process answered on time again.
    let (back_run, restart_seq) = match (kill.role, kill.kind) {
        (Role::DriveIo, FaultKind::Kill) => {
            let r = runs.get(kill.run + 1);
            (r, r.and_then(|r| r.states.keys().next().copied()))
        }
        (Role::DriveIo, FaultKind::Stop(_)) => {
            (Some(run), run.states.range(last_seq + 1..).find(|(_, s)| s.t_ns >= resumed_ns).map(|(k, _)| *k))
        }
        (Role::Observer, _) => {
            let back =
                run.predictions.range(last_seq + 2..).find(|(k, p)| p.t_ns >= resumed_ns && on_time(**k - 1, p.t_ns));
            (Some(run), back.map(|(k, _)| *k))
        }
        (Role::Controller, _) => {
            let back = run.commands.range(last_seq + 2..).find(|(k, c)| c.t_ns >= resumed_ns && on_time(**k, c.t_ns));
            (Some(run), back.map(|(k, _)| *k))
        }
        _ => {
            let back = heartbeats.range(last_seq + 2..).find(|(k, h)| h.t_ns >= resumed_ns && on_time(**k, h.t_ns));
            (Some(run), back.map(|(k, _)| *k))
        }
    };
    // Period p ran normally if state p+1 says so.
    let first_abnormal = run.states.range(last_seq + 1..).find(|(_, s)| !normal(s)).map(|(k, _)| k - 1);
    let safe_cycles =
        run.states.range(last_seq + 1..).find(|(_, s)| s.flags & STATE_FLAG_SAFE != 0).map(|(k, _)| k - 1 - last_seq);
    let recovered = match (back_run, restart_seq) {
        (Some(r), Some(start)) => r
            .states
            .range(start.max(first_abnormal.unwrap_or(0)) + 1..)
            .find(|(_, s)| normal(s))
            .map(|(k, _)| (r, k - 1)),
        _ => None,
    };
    let end_same_run = match recovered {
        Some((r, p)) if std::ptr::eq(r, run) => p,
        _ => run.states.keys().next_back().copied().unwrap_or(last_seq),
    };
    // State k+1 reports the torque of period k: periods last+1 .. p-1 lie
    // between the fault and the recovery.
    let max_torque = run
        .states
        .range(last_seq + 2..(end_same_run + 1).max(last_seq + 2))
        .map(|(_, s)| s.u_applied_nm.abs())
        .chain(
            recovered
                .iter()
                .filter(|(r, _)| !std::ptr::eq(*r, run))
                .flat_map(|(r, p)| r.states.range(..=*p).map(|(_, s)| s.u_applied_nm.abs())),
        )
        .fold(0.0_f64, f64::max);
    let resume_torque = recovered
        .map(|(r, p)| r.states.range(p + 1..=p + 51).map(|(_, s)| s.u_applied_nm.abs()).fold(0.0_f64, f64::max));
    let last_state = run.states.keys().next_back().copied().unwrap_or(0);
    let commands_without_state = run.commands.keys().filter(|k| **k > last_state).count() as u64;
    let window = (0.025 / (period_ms / 1e3)) as u64;
    let before = (0.01 / (period_ms / 1e3)) as u64;
    let (recovery_ms, outage_ms, back) = match (recovered, restart_seq) {
        (Some((r, p)), Some(start)) => {
            let outage = if std::ptr::eq(r, run) {
                Some((p - last_seq) as f64 * period_ms)
            } else {
                // A new drive-io run: its cycles count from its own start.
                None
            };
            (Some(p.saturating_sub(start) as f64 * period_ms), outage, Some((r, p)))
        }
        _ => (None, None, None),
    };
    // When the torque never stopped (observer loss with `continue`, a stall
    // within its budget) the kick is the error growth from the fault on.
    let back = match (kill.role, safe_cycles) {
        (_, None) => Some((run, last_seq)),
        _ => back,
    };
    let error_growth_nm = back.and_then(|(r, p)| error_growth(r, p, window));
    let kick_nm = back.zip(error_growth_nm).map(|((r, p), g)| (g - oscillation(r, p, before)).max(0.0));
    let kick_host_stall = back.and_then(|(r, p)| host_stall(r, p, p + window, Some(kill.role), stale_ns, period_ns));
    // Around this fault only (0.5 s either side), so other faults' outages do not count.
    let margin = (0.5 / (period_ms / 1e3)) as u64;
    let outage_end = recovered.filter(|(r, _)| std::ptr::eq(*r, run)).map_or(last_state, |(_, p)| p + 1);
    let first_state = run.states.keys().next().copied().unwrap_or(0);
    let (lo, hi) = (last_seq.saturating_sub(margin).max(first_state), (outage_end + margin).min(last_state));
    let mut lost: Vec<String> =
        missing_outside(&run.states, lo, hi, u64::MAX, u64::MAX).iter().map(|k| format!("state {k}")).collect();
    if kill.role != Role::Observer {
        let missing = missing_outside(&run.predictions, lo + 1, hi, last_seq, outage_end);
        lost.extend(missing.iter().map(|k| format!("prediction {k}")));
    }
    if kill.role != Role::Controller {
        let missing = missing_outside(&run.commands, lo + 1, hi, last_seq, outage_end);
        lost.extend(missing.iter().map(|k| format!("command {k}")));
    }
    let lost_messages = lost.len() as u64;
    lost.truncate(10);
    Ok(KillReport {
        role: kill.role.name(),
        last_seq,
        detect_cycles,
        safe_cycles,
        max_torque_after_kill_nm: max_torque,
        max_torque_resume_nm: resume_torque,
        commands_without_state,
        recovery_ms,
        outage_ms,
        error_growth_nm,
        kick_nm,
        host_stall: stall_of_host,
        host_trips,
        kick_host_stall,
        lost_messages,
        lost,
    })
}

/// Whether the supervisor reported the observer loss as degraded operation.
pub fn degraded_after(run: &Run, seq: u64) -> bool {
    run.safeties.iter().any(|h| h.seq > seq && h.flags & SAFETY_FLAG_DEGRADED != 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Header;

    fn record(seqs: &[(u64, u32)]) -> Record {
        let frames =
            seqs.iter().map(|&(seq, flags)| Frame::State(StateMsg { seq, flags, ..Default::default() })).collect();
        Record {
            version: 2,
            header: Header {
                contract_version: sea_core::msg::CONTRACT_VERSION,
                prefix: "t".into(),
                clock: "lockstep".into(),
                config_toml: String::new(),
            },
            frames,
            torn: false,
            complete: true,
            damage: Vec::new(),
            header_repaired: false,
        }
    }

    #[test]
    fn a_restart_starts_a_run_and_an_end_state_repeating_the_last_cycle_does_not() {
        let r = runs(&record(&[(0, 0), (1, 0), (2, 0), (2, STATE_FLAG_END)]));
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].states[&2].flags, 0, "the state of cycle 2 is kept");
        let r = runs(&record(&[(0, 0), (1, 0), (2, STATE_FLAG_END), (0, 0), (1, 0)]));
        assert_eq!(r.len(), 2, "drive-io restarted");
    }
}
