//! `sea bench faults`: SIGKILL each process many times at random instants
//! of a realtime run, with `sea up` restarting it and an operator reset
//! after each restart, and summarise from the record: detection and
//! safe-state latency in cycles, the largest torque after a kill, recovery
//! time, the force kick, and whether the record lost anything.

use std::time::Duration;

use sea_core::msg::Role;
use serde::Serialize;

use crate::stack::faults::{analyse, runs, KillReport, Session, SessionOptions};

/// min / median / max of a set of values (None when the set is empty).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spread {
    /// Smallest.
    pub min: f64,
    /// Median.
    pub median: f64,
    /// Largest.
    pub max: f64,
    /// How many values.
    pub n: usize,
}

impl Spread {
    fn of(mut v: Vec<f64>) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some(Self { min: v[0], median: v[v.len() / 2], max: v[v.len() - 1], n: v.len() })
    }
}

/// The summary for one role.
#[derive(Debug, Clone, Serialize)]
pub struct RoleFaults {
    /// The killed process.
    pub role: &'static str,
    /// Kills made.
    pub kills: usize,
    /// Kills the record could be analysed for.
    pub analysed: usize,
    /// Cycles from the last message to the supervisor flagging the loss.
    pub detect_cycles: Option<Spread>,
    /// Cycles from the last message to the first period in the safe state.
    pub safe_cycles: Option<Spread>,
    /// Largest |torque| between a kill and its recovery, N m.
    pub max_torque_after_kill_nm: f64,
    /// Largest |torque| over the 25 ms after torque came back, N m.
    pub max_torque_resume_nm: Option<Spread>,
    /// From the restarted process's first message to torque back, ms.
    pub recovery_ms: Option<Spread>,
    /// From the killed process's last message to torque back, ms.
    pub outage_ms: Option<Spread>,
    /// Force kick after torque came back, N m.
    pub kick_nm: Option<Spread>,
    /// Force error growth (kick before subtracting the ringing already there), N m.
    pub error_growth_nm: Option<Spread>,
    /// Survivors' messages missing from the record within 0.5 s of each kill (outages excluded), in total.
    pub lost_messages: u64,
    /// Which ones (the first few of each kill), e.g. "command 1234".
    pub lost: Vec<String>,
    /// Commands published for cycles that were never sampled, in total.
    pub commands_without_state: u64,
    /// Trips found between kills (not caused by one), with their reasons; reset before the next kill.
    pub trips_between_kills: Vec<String>,
}

/// A small deterministic generator for the kill instants.
struct XorShift(u64);

impl XorShift {
    fn next_unit(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Kill `role` `kills` times at random instants 0.2-0.5 s apart.
pub fn role(role: Role, kills: usize, sets: &[String], seed: u64, realtime_setup: bool) -> anyhow::Result<RoleFaults> {
    let mut rng = XorShift(seed.max(1));
    let opts = SessionOptions {
        prefix: format!("bf{}{}", std::process::id(), role as u32),
        sets: sets.to_vec(),
        duration_s: 2.0 + kills as f64 * 0.8,
        restart: vec![role],
        exe: crate::stack::this_exe()?,
        realtime_setup,
    };
    let mut session = Session::start(&opts)?;
    let mut made = Vec::new();
    let mut trips_between_kills = Vec::new();
    for _ in 0..kills {
        std::thread::sleep(Duration::from_secs_f64(0.2 + 0.3 * rng.next_unit()));
        if let Some(reason) = session.clear_trip(Duration::from_secs(5))? {
            trips_between_kills.push(reason);
            std::thread::sleep(Duration::from_millis(200));
        }
        let kill = session.kill(role)?;
        session.recover(&kill, Duration::from_secs(10))?;
        made.push(kill);
    }
    std::thread::sleep(Duration::from_millis(300));
    let config = session.config.clone();
    let (_, record) = session.finish()?;
    let all = runs(&record);
    let reports: Vec<KillReport> = made.iter().filter_map(|k| analyse(&all, k, &config).ok()).collect();
    let spread = |f: &dyn Fn(&KillReport) -> Option<f64>| Spread::of(reports.iter().filter_map(f).collect());
    Ok(RoleFaults {
        role: role.name(),
        kills: made.len(),
        analysed: reports.len(),
        detect_cycles: spread(&|r| r.detect_cycles.map(|c| c as f64)),
        safe_cycles: spread(&|r| r.safe_cycles.map(|c| c as f64)),
        max_torque_after_kill_nm: reports.iter().map(|r| r.max_torque_after_kill_nm).fold(0.0, f64::max),
        max_torque_resume_nm: spread(&|r| r.max_torque_resume_nm),
        recovery_ms: spread(&|r| r.recovery_ms),
        outage_ms: spread(&|r| r.outage_ms),
        kick_nm: spread(&|r| r.kick_nm),
        error_growth_nm: spread(&|r| r.error_growth_nm),
        lost_messages: reports.iter().map(|r| r.lost_messages).sum(),
        lost: reports.iter().flat_map(|r| r.lost.iter().cloned()).collect(),
        commands_without_state: reports.iter().map(|r| r.commands_without_state).sum(),
        trips_between_kills,
    })
}
