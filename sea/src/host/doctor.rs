//! `sea doctor`: a preflight of this machine against a config. It probes
//! what the machine allows (SCHED_FIFO, memory locking, CPUs, governor),
//! runs the bare timer floor at the stack's rate, CPUs and priorities for a
//! while and measures the CPU steal meanwhile, then judges each budget of
//! the config against the worst stall seen, and says which host profile
//! (`config/profiles/`) this machine supports. Budgets are safety
//! parameters: nothing here changes them.

use sea_core::msg::Role;
use sea_core::Config;
use serde::Serialize;

use super::{capabilities, Capabilities};
use crate::bench::floor::{of_stack, Floor, FloorRun};

/// How a budget fares against the stalls seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outlook {
    /// The worst stall is under half the budget.
    Ok,
    /// The worst stall is over half the budget: one a little longer trips.
    AtRisk,
    /// A stall as long as the budget was seen: expect trips.
    ExpectTrips,
}

/// One budget of the config judged against the floor.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Verdict {
    /// The config key of the budget.
    pub key: &'static str,
    /// The role it covers.
    pub role: &'static str,
    /// The budget, ms.
    pub budget_ms: f64,
    /// The worst stall seen, ms.
    pub worst_stall_ms: f64,
    /// How it fares.
    pub outlook: Outlook,
    /// One line for people.
    pub text: String,
}

/// A host profile: a set of budgets, and whether this machine holds them.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProfileFit {
    /// The profile's name (`config/profiles/NAME.toml`).
    pub name: &'static str,
    /// Its smallest budget, ms.
    pub smallest_budget_ms: f64,
    /// The worst stall seen is under half of it.
    pub supported: bool,
}

/// The whole preflight.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// What the machine allows and has.
    pub machine: Capabilities,
    /// The CPU each role is pinned to by `[stack.cpu]` (role, CPU; unpinned roles left out).
    pub pinned: Vec<(&'static str, usize)>,
    /// Pinned CPUs that this machine does not have.
    pub missing_cpus: Vec<usize>,
    /// How long the floor ran, s.
    pub duration_s: f64,
    /// The bare timer floor at the stack's rate, CPUs and priorities.
    pub floor: Floor,
    /// CPU steal over the floor's run, % (None: not measurable here).
    pub steal_pct: Option<f64>,
    /// Each budget against the worst stall.
    pub verdicts: Vec<Verdict>,
    /// The host profiles and which this machine supports.
    pub profiles: Vec<ProfileFit>,
}

impl Report {
    /// The verdicts worse than `Ok`.
    pub fn at_risk(&self) -> impl Iterator<Item = &Verdict> {
        self.verdicts.iter().filter(|v| v.outlook != Outlook::Ok)
    }

    /// The report as lines for people.
    pub fn lines(&self) -> Vec<String> {
        let m = &self.machine;
        let yes = |b: bool| if b { "yes" } else { "NO" };
        let mut out = vec![
            format!("CPUs: {}; pinned by [stack.cpu]: {}", m.cpus, pinned_text(&self.pinned)),
            format!("SCHED_FIFO allowed: {}; memory locking allowed: {}", yes(m.rt_priority), yes(m.memory_lock)),
            format!(
                "kernel PREEMPT_RT: {}; frequency governor: {}",
                yes(m.preempt_rt),
                if m.governors.is_empty() { "not readable".to_string() } else { m.governors.join(", ") }
            ),
        ];
        if !self.missing_cpus.is_empty() {
            out.push(format!("pinned CPUs this machine does not have: {:?}", self.missing_cpus));
        }
        let f = &self.floor;
        out.push(format!(
            "timer floor over {:.0} s ({} thread(s)): p50 {:.0} us, p99 {:.0} us, p99.9 {:.0} us, max {:.2} ms; late (beyond {:.0} us) {:.3} % of cycles",
            self.duration_s,
            f.threads,
            f.late_us[0],
            f.late_us[1],
            f.late_us[2],
            f.late_us[3] / 1e3,
            f.deadline_us,
            100.0 * f.late_fraction
        ));
        out.push(match self.steal_pct {
            Some(s) => format!("CPU steal over the same time: {s:.1} %"),
            None => "CPU steal: not measurable here".into(),
        });
        out.extend(self.verdicts.iter().map(|v| v.text.clone()));
        let supported: Vec<&str> = self.profiles.iter().filter(|p| p.supported).map(|p| p.name).collect();
        out.push(match supported.first() {
            Some(best) => format!("host profile this machine supports: {best} (config/profiles/{best}.toml)"),
            None => "host profile: none of config/profiles/ holds here (stalls beyond half of every profile's smallest budget)".into(),
        });
        out
    }
}

fn pinned_text(pinned: &[(&str, usize)]) -> String {
    if pinned.is_empty() {
        return "none".into();
    }
    pinned.iter().map(|(r, c)| format!("{r} {c}")).collect::<Vec<_>>().join(", ")
}

/// The budgets of `config` that a stall can exceed: (key, role, cycles).
fn budgets(config: &Config) -> [(&'static str, Role, u32); 5] {
    let sv = &config.supervisor;
    [
        ("supervisor.observer_budget_cycles", Role::Observer, sv.observer_budget_cycles),
        ("drive.command_budget_cycles", Role::Controller, config.drive.command_budget_cycles),
        ("supervisor.miss_streak_max", Role::DriveIo, sv.miss_streak_max),
        ("supervisor.lease_cycles", Role::Supervisor, sv.lease_cycles),
        ("supervisor.drive_io_budget_cycles", Role::DriveIo, sv.drive_io_budget_cycles),
    ]
}

/// Judge each budget of `config` against the worst stall seen, ms.
pub fn verdicts(config: &Config, worst_stall_ms: f64) -> Vec<Verdict> {
    let period_ms = config.timing.sample_period_s * 1e3;
    budgets(config)
        .into_iter()
        .map(|(key, role, cycles)| {
            let budget_ms = f64::from(cycles) * period_ms;
            let outlook = if worst_stall_ms >= budget_ms {
                Outlook::ExpectTrips
            } else if worst_stall_ms >= budget_ms / 2.0 {
                Outlook::AtRisk
            } else {
                Outlook::Ok
            };
            let seen = format!(
                "stalls up to {worst_stall_ms:.1} ms seen; the {}'s budget ({key}) is {budget_ms:.1} ms",
                role.name()
            );
            let text = match outlook {
                Outlook::Ok => format!("ok: {seen}"),
                Outlook::AtRisk => format!("at risk: {seen}: a stall a little longer trips"),
                Outlook::ExpectTrips => format!("{seen}: expect trips"),
            };
            Verdict { key, role: role.name(), budget_ms, worst_stall_ms, outlook, text }
        })
        .collect()
}

/// The host profiles shipped in `config/profiles/`, smallest budgets first.
pub const PROFILES: [(&str, &str); 2] = [
    ("quiet-rt", include_str!("../../../config/profiles/quiet-rt.toml")),
    ("shared-vm", include_str!("../../../config/profiles/shared-vm.toml")),
];

/// Each profile (the defaults with its keys) and whether a machine whose
/// worst stall is `worst_stall_ms` holds it.
pub fn profile_fits(worst_stall_ms: f64) -> Vec<ProfileFit> {
    PROFILES
        .iter()
        .filter_map(|(name, text)| {
            let config = Config::load(Some(text), &[]).ok()?;
            let period_ms = config.timing.sample_period_s * 1e3;
            let smallest = budgets(&config).iter().map(|b| f64::from(b.2) * period_ms).fold(f64::INFINITY, f64::min);
            Some(ProfileFit { name, smallest_budget_ms: smallest, supported: worst_stall_ms < smallest / 2.0 })
        })
        .collect()
}

/// Run the preflight for `duration_s` against `config` (`realtime`: the
/// timers at the configured FIFO priorities, as the stack would run).
pub fn run(config: &Config, duration_s: f64, realtime: bool) -> Report {
    let machine = capabilities();
    let c = &config.stack.cpu;
    let pinned: Vec<(&'static str, usize)> = [
        (Role::DriveIo, c.drive_io),
        (Role::Observer, c.observer),
        (Role::Controller, c.controller),
        (Role::Supervisor, c.supervisor),
    ]
    .into_iter()
    .filter_map(|(r, cpu)| usize::try_from(cpu).ok().map(|cpu| (r.name(), cpu)))
    .collect();
    let mut missing_cpus: Vec<usize> = pinned.iter().map(|p| p.1).filter(|c| *c >= machine.cpus).collect();
    missing_cpus.dedup();
    let FloorRun { floor, steal_pct } = of_stack(config, duration_s, realtime && machine.rt_priority);
    let worst_ms = floor.late_us[3] / 1e3;
    Report {
        verdicts: verdicts(config, worst_ms),
        profiles: profile_fits(worst_ms),
        machine,
        pinned,
        missing_cpus,
        duration_s,
        floor,
        steal_pct,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_budget_is_judged_against_the_worst_stall() {
        let c = Config::default();
        let v = verdicts(&c, 28.8);
        let observer = v.iter().find(|v| v.key == "supervisor.observer_budget_cycles").unwrap();
        assert_eq!(observer.outlook, Outlook::ExpectTrips);
        assert_eq!(
            observer.text,
            "stalls up to 28.8 ms seen; the observer's budget (supervisor.observer_budget_cycles) is 20.0 ms: expect trips"
        );
        let drive = v.iter().find(|v| v.key == "supervisor.drive_io_budget_cycles").unwrap();
        assert_eq!(drive.outlook, Outlook::Ok, "100 ms");
        assert!(verdicts(&c, 12.0).iter().any(|v| v.outlook == Outlook::AtRisk));
        assert!(verdicts(&c, 1.0).iter().all(|v| v.outlook == Outlook::Ok));
    }

    #[test]
    fn the_profiles_load_and_the_tighter_needs_a_quieter_machine() {
        let fits = profile_fits(3.0);
        assert_eq!(fits.len(), PROFILES.len(), "every profile is a valid config");
        assert_eq!(
            fits.iter().map(|f| (f.name, f.supported)).collect::<Vec<_>>(),
            [("quiet-rt", false), ("shared-vm", true)]
        );
        assert!(profile_fits(0.3).iter().all(|f| f.supported));
        assert!(profile_fits(50.0).iter().all(|f| !f.supported));
    }
}
