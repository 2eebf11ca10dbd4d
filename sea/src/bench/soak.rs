//! `sea bench soak`: a long realtime run of the whole stack, and what it
//! shows about the stack rather than about this machine's quiet moments:
//!
//! - the resident memory of every role at the start and at the end;
//! - every trip, with the stall it names measured against the budget it
//!   exceeded (a trip the supervisor did not flag as explained by a stall is
//!   an *unexplained* trip: a fault of the stack);
//! - the timer floor and the CPU steal before and after, and the steal
//!   during the run;
//! - the record's condition and the frames it lost.
//!
//! With `rearm`, the run sends a reset after each explained trip, so that it
//! arms again and goes on (for the soak only, never by default).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use sea_core::config::Robot;
use sea_core::msg::{OperatorAction, Role, SafetyMsg, SAFETY_FLAG_EXPLAINED};
use sea_core::Config;
use sea_ipc::operator::Operator;
use sea_ipc::process::ClockMode;
use sea_ipc::stop::StopFlag;
use serde::Serialize;

use crate::bench::floor::{of_stack, FloorRun};
use crate::host::StealMeter;
use crate::record::trips::{TripLog, TripReport};
use crate::record::Frame;
use crate::stack::recorded_run::{prepare, Prepared};

/// One role's resident memory, KiB.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Rss {
    /// The role.
    pub role: &'static str,
    /// At the start (once armed and warmed up), KiB.
    pub start_kib: u64,
    /// At the end, KiB.
    pub end_kib: u64,
    /// Growth, % of the start.
    pub growth_pct: f64,
}

/// The record's condition.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RecordCheck {
    /// What the reader found besides the frames (empty: nothing wrong).
    pub condition: String,
    /// The end frame is present (the run stopped in order).
    pub complete: bool,
    /// Message frames read.
    pub frames: u64,
    /// Cycles whose state, prediction, command or heartbeat is missing, per kind.
    pub lost: BTreeMap<&'static str, u64>,
}

/// The result of one soak.
#[derive(Debug, Clone, Serialize)]
pub struct Soak {
    /// Requested run length, s.
    pub duration_s: f64,
    /// Cycles the stack ran.
    pub cycles: u64,
    /// Floor and steal before the run.
    pub before: FloorRun,
    /// Floor and steal after it.
    pub after: FloorRun,
    /// CPU steal during the run, %.
    pub steal_during_pct: Option<f64>,
    /// Resident memory per role.
    pub rss: Vec<Rss>,
    /// Every trip, in order.
    pub trips: Vec<TripReport>,
    /// Trips not explained by a stall beyond their budget.
    pub unexplained_trips: usize,
    /// Resets sent to re-arm after an explained trip (`--rearm`).
    pub rearms: usize,
    /// The cycle torque was first armed at (None: never).
    pub armed_at: Option<u64>,
    /// The record.
    pub record: RecordCheck,
    /// Where the record was kept because the run was not sound (to export or
    /// replay; None: sound, and the record was removed with the run).
    pub kept_record: Option<PathBuf>,
}

impl Soak {
    /// Whether the run shows the stack sound: no unexplained trip, a complete
    /// record without lost frames.
    pub fn sound(&self) -> bool {
        self.unexplained_trips == 0 && self.record.sound()
    }
}

impl RecordCheck {
    /// Complete, and no cycle lost a message.
    pub fn sound(&self) -> bool {
        self.complete && self.lost.values().all(|n| *n == 0)
    }
}

/// The resident set of process `pid`, KiB (None: gone or unreadable).
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The roles' pids as their statuses say, newest first wins.
fn note_pids(op: &mut Operator, pids: &mut BTreeMap<u32, u32>) -> anyhow::Result<()> {
    while let Some(s) = op.next_status()? {
        pids.insert(s.role, s.pid);
    }
    Ok(())
}

/// Soak `config` on the realtime stack for `duration_s`, with the floor run
/// for `floor_s` before and after; `rearm`: reset after each explained trip.
pub fn soak(config: &Config, duration_s: f64, floor_s: f64, rearm: bool, realtime: bool) -> anyhow::Result<Soak> {
    let before = of_stack(config, floor_s, realtime);
    let Prepared { dir, record, opts } = prepare(&config.to_toml(), ClockMode::Realtime, duration_s, realtime, "soak")?;
    let prefix = opts.prefix.clone();
    let stop = StopFlag::manual();
    let robot = Robot::one(config.clone());
    let steal = StealMeter::start();
    let launcher = {
        let stop = stop.clone();
        std::thread::spawn(move || crate::stack::up_robot(&opts, &robot, &stop))
    };
    let watched = watch(&prefix, duration_s, rearm, &launcher);
    let steal_during_pct = steal.percent();
    if watched.is_err() {
        stop.request();
    }
    let outcome = launcher.join().map_err(|_| anyhow::anyhow!("the launcher thread panicked"))??;
    let watched = watched?;
    let after = of_stack(config, floor_s, realtime);
    let soak = check_record(&record, config).and_then(|(check, trips, armed_at, cycles)| {
        if !outcome.clean() {
            anyhow::bail!("the stack did not exit cleanly: {:?}", outcome.exits);
        }
        let unexplained_trips = trips.iter().filter(|t| !t.explained).count();
        Ok(Soak {
            duration_s,
            cycles,
            before,
            after,
            steal_during_pct,
            rss: watched.rss,
            trips,
            unexplained_trips,
            rearms: watched.rearms,
            armed_at,
            record: check,
            kept_record: None,
        })
    });
    let soak = soak.map(|mut s| {
        if !s.sound() {
            s.kept_record = keep(&record);
        }
        s
    });
    let _ = std::fs::remove_dir_all(&dir);
    soak
}

/// Move the record of a run that was not sound out of the run's folder, to
/// `sea-soak-<pid>.rec` in the temp dir; its path (None: it could not be moved).
fn keep(record: &Path) -> Option<PathBuf> {
    let kept = std::env::temp_dir().join(format!("sea-soak-{}.rec", std::process::id()));
    std::fs::rename(record, &kept).ok().map(|()| kept)
}

/// What watching the live stack gave.
struct Watched {
    rss: Vec<Rss>,
    rearms: usize,
}

/// Watch the running stack: take each role's RSS once armed (plus a
/// warm-up) and near the end, and with `rearm` reset after each explained trip.
fn watch(
    prefix: &str,
    duration_s: f64,
    rearm: bool,
    launcher: &std::thread::JoinHandle<anyhow::Result<crate::stack::UpOutcome>>,
) -> anyhow::Result<Watched> {
    const WARM_UP: Duration = Duration::from_secs(5);
    let started = Instant::now();
    let mut op = loop {
        match Operator::connect(prefix, &format!("soakwatch{}", std::process::id())) {
            Ok(op) => break op,
            Err(_) if started.elapsed() < Duration::from_secs(30) && !launcher.is_finished() => {
                std::thread::sleep(Duration::from_millis(50))
            }
            Err(e) => return Err(e.context("connecting to the soaked stack")),
        }
    };
    let end_at = Duration::from_secs_f64((duration_s - 2.0).max(duration_s * 0.9));
    let mut pids: BTreeMap<u32, u32> = BTreeMap::new();
    let mut start_rss: Option<BTreeMap<u32, u64>> = None;
    let mut end_rss: BTreeMap<u32, u64> = BTreeMap::new();
    let mut armed_since: Option<Instant> = None;
    let mut rearms = 0;
    let mut reset_sent: Option<Instant> = None;
    while !launcher.is_finished() {
        note_pids(&mut op, &mut pids)?;
        let mut newest: Option<SafetyMsg> = None;
        while let Some(h) = op.next_safety()? {
            newest = h.get(0).copied();
        }
        if let Some(h) = newest {
            if h.enable == 1 {
                armed_since.get_or_insert_with(Instant::now);
            }
            let explained = h.trip_code != 0 && h.flags & SAFETY_FLAG_EXPLAINED != 0;
            let waited = reset_sent.is_none_or(|t| t.elapsed() > Duration::from_millis(500));
            if rearm && explained && waited {
                op.send_operator(OperatorAction::Reset)?;
                reset_sent = Some(Instant::now());
                rearms += 1;
            }
        }
        if start_rss.is_none() && armed_since.is_some_and(|t| t.elapsed() >= WARM_UP) {
            start_rss = Some(pids.iter().filter_map(|(r, p)| Some((*r, rss_kib(*p)?))).collect());
        }
        if started.elapsed() >= end_at && end_rss.is_empty() {
            end_rss = pids.iter().filter_map(|(r, p)| Some((*r, rss_kib(*p)?))).collect();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let start = start_rss.unwrap_or_default();
    let rss = start
        .iter()
        .filter_map(|(role, a)| {
            let b = *end_rss.get(role)?;
            let name = Role::from_u32(*role).map_or("unknown", Role::name);
            Some(Rss { role: name, start_kib: *a, end_kib: b, growth_pct: 100.0 * (b as f64 - *a as f64) / *a as f64 })
        })
        .collect();
    Ok(Watched { rss, rearms })
}

/// Read the record once, frame by frame: its condition, the cycles with a
/// missing message per kind, every trip, the first armed cycle and the cycle count.
fn check_record(path: &Path, config: &Config) -> anyhow::Result<(RecordCheck, Vec<TripReport>, Option<u64>, u64)> {
    const KINDS: [&str; 4] = ["state", "prediction", "command", "safety"];
    let mut seen: Vec<u8> = Vec::new();
    let mut trips = TripLog::default();
    let mut armed_at = None;
    let mut frames = 0u64;
    let period = config.timing.sample_period_s;
    let mark = |seen: &mut Vec<u8>, seq: u64, bit: u8| {
        let i = seq as usize;
        if seen.len() <= i {
            seen.resize(i + 1, 0);
        }
        seen[i] |= bit;
    };
    let record = crate::record::visit(path, &mut |f| {
        frames += 1;
        match f {
            Frame::State(s) => mark(&mut seen, s.seq, 1),
            Frame::Prediction(p) => mark(&mut seen, p.seq, 2),
            Frame::Command(c) => mark(&mut seen, c.seq, 4),
            Frame::Safety(h) => {
                if h.silent_cycles == 0 {
                    mark(&mut seen, h.seq, 8);
                }
                if h.enable == 1 && armed_at.is_none() {
                    armed_at = Some(h.seq);
                }
                trips.on_heartbeat(&h, period);
            }
            _ => {}
        }
    })?;
    // The last state closes the run (no command answers it); the controller's
    // first answer may come a few cycles in.
    let last = seen.len().saturating_sub(1);
    let first_command = seen.iter().position(|s| s & 4 != 0).unwrap_or(last);
    let mut lost: BTreeMap<&'static str, u64> = KINDS.iter().map(|k| (*k, 0)).collect();
    for (k, s) in seen.iter().enumerate().take(last) {
        for (i, kind) in KINDS.iter().enumerate() {
            let from = if i == 0 { 0 } else { first_command };
            if k >= from && s & (1 << i) == 0 {
                *lost.entry(kind).or_default() += 1;
            }
        }
    }
    let check = RecordCheck { condition: record.condition(), complete: record.complete && !record.torn, frames, lost };
    Ok((check, trips.trips, armed_at, last as u64))
}

/// The soak's lines for people.
pub fn lines(s: &Soak) -> Vec<String> {
    let floor = |f: &FloorRun| {
        format!(
            "p99 {:.0} us, p99.9 {:.0} us, max {:.2} ms, steal {}",
            f.floor.late_us[1],
            f.floor.late_us[2],
            f.floor.late_us[3] / 1e3,
            f.steal_pct.map_or("-".into(), |p| format!("{p:.1} %"))
        )
    };
    let mut out = vec![
        format!("soak of {:.0} s: {} cycles, armed at cycle {:?}", s.duration_s, s.cycles, s.armed_at),
        format!("floor before: {}", floor(&s.before)),
        format!("floor after:  {}", floor(&s.after)),
        format!("steal during the run: {}", s.steal_during_pct.map_or("-".into(), |p| format!("{p:.1} %"))),
    ];
    for r in &s.rss {
        out.push(format!("rss {}: {} -> {} KiB ({:+.2} %)", r.role, r.start_kib, r.end_kib, r.growth_pct));
    }
    for t in &s.trips {
        let how = if t.explained { "explained" } else { "UNEXPLAINED" };
        out.push(format!("trip at {:.3} s (cycle {}, code {}), {how}: {}", t.t_s, t.seq, t.code, t.text));
    }
    out.push(format!("trips: {} ({} unexplained), re-armed {} times", s.trips.len(), s.unexplained_trips, s.rearms));
    let lost: Vec<String> = s.record.lost.iter().map(|(k, n)| format!("{k} {n}")).collect();
    out.push(format!(
        "record: {} frames, {}, lost cycles: {}; {}",
        s.record.frames,
        if s.record.complete { "complete" } else { "NOT complete" },
        lost.join(", "),
        if s.record.condition.is_empty() { "no damage" } else { &s.record.condition }
    ));
    if let Some(p) = &s.kept_record {
        out.push(format!("record kept for a look: {} (sea export, sea replay)", p.display()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_has_a_resident_set() {
        assert!(rss_kib(std::process::id()).is_some_and(|k| k > 0));
    }
}
