//! The host's stalls in a recorded realtime run, from the messages' own
//! time stamps: how late drive-io woke for each cycle (and the periods it
//! skipped), and how long after its state each other role answered. A
//! fault run judges the stack's reaction to the fault it injected only
//! where no other stall held a role up; elsewhere the run shows the host,
//! not the fault (see `docs/design/hosts.md`).

use sea_core::msg::Role;
use serde::Serialize;

use super::faults::Run;

/// The longest stall of a role in a stretch of cycles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HostStall {
    /// The cycle it held up.
    pub seq: u64,
    /// The role it held up.
    pub role: Role,
    /// How late that role was, ms.
    pub late_ms: f64,
}

impl std::fmt::Display for HostStall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {:.1} ms late at cycle {}", self.role.name(), self.late_ms, self.seq)
    }
}

/// How late each role was for cycle `k`, ns: drive-io against its due
/// instant (and the periods it skipped before it), the observer's
/// prediction of k after the state of k-1, the controller's command and the
/// supervisor's heartbeat of k (sent at `beat_ns`) after the state of k.
fn lateness(run: &Run, k: u64, beat_ns: Option<u64>, period_ns: u64) -> [(Role, u64); 4] {
    let state = run.states.get(&k);
    let before = k.checked_sub(1).and_then(|j| run.states.get(&j));
    let after = |t: Option<u64>, s: Option<&sea_core::msg::StateMsg>| match (t, s) {
        (Some(t), Some(s)) => t.saturating_sub(s.t_ns),
        _ => 0,
    };
    let drive = state.map_or(0, |s| {
        let woke = s.t_ns.saturating_sub(s.due_ns);
        let skipped = before.map_or(0, |b| s.due_ns.saturating_sub(b.due_ns + period_ns));
        woke.max(skipped)
    });
    [
        (Role::DriveIo, drive),
        (Role::Observer, after(run.predictions.get(&k).map(|p| p.t_ns), before)),
        (Role::Controller, after(run.commands.get(&k).map(|c| c.t_ns), state)),
        (Role::Supervisor, after(beat_ns, state)),
    ]
}

/// The longest stall beyond `allowance_ns` in cycles `lo..=hi` of `run`
/// of a role other than `faulted` (None: no role but the faulted one was
/// held up that long). `period_ns` is the sample period.
pub fn host_stall(
    run: &Run,
    lo: u64,
    hi: u64,
    faulted: Option<Role>,
    allowance_ns: u64,
    period_ns: u64,
) -> Option<HostStall> {
    // Each cycle's heartbeat (the first one; not those sent while drive-io was silent).
    let mut beats = std::collections::BTreeMap::new();
    for h in run.safeties.iter().filter(|h| h.silent_cycles == 0 && (lo..=hi).contains(&h.seq)) {
        beats.entry(h.seq).or_insert(h.t_ns);
    }
    let mut worst: Option<HostStall> = None;
    for k in lo..=hi {
        for (role, late) in lateness(run, k, beats.get(&k).copied(), period_ns) {
            let late_ms = late as f64 / 1e6;
            if Some(role) != faulted && late > allowance_ns && worst.is_none_or(|w| late_ms > w.late_ms) {
                worst = Some(HostStall { seq: k, role, late_ms });
            }
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::msg::{CommandMsg, PredictionMsg, SafetyMsg, StateMsg};

    const T: u64 = 500_000;

    /// A run of `n` cycles answered 50 us after each state, drive-io on time.
    fn run(n: u64) -> Run {
        let mut r = Run::default();
        for k in 0..n {
            let t = k * T + 10_000;
            r.states.insert(k, StateMsg { seq: k, t_ns: t, due_ns: k * T, ..Default::default() });
            r.predictions.insert(k + 1, PredictionMsg { seq: k + 1, t_ns: t + 50_000, ..Default::default() });
            r.commands.insert(k, CommandMsg { seq: k, t_ns: t + 80_000, ..Default::default() });
            r.safeties.push(SafetyMsg { seq: k, t_ns: t + 125_000, ..Default::default() });
        }
        r
    }

    #[test]
    fn a_role_held_up_beyond_the_allowance_is_found_unless_it_is_the_faulted_one() {
        let mut r = run(100);
        assert_eq!(host_stall(&r, 0, 99, None, 2_000_000, T), None, "answers within 125 us are no stall");
        r.commands.get_mut(&40).unwrap().t_ns += 6_000_000;
        let s = host_stall(&r, 0, 99, None, 2_000_000, T).expect("the controller 6 ms late");
        assert_eq!((s.seq, s.role), (40, Role::Controller));
        assert!((s.late_ms - 6.08).abs() < 1e-9, "{s}");
        assert_eq!(host_stall(&r, 0, 99, Some(Role::Controller), 2_000_000, T), None);
        assert_eq!(host_stall(&r, 41, 99, None, 2_000_000, T), None, "outside the stretch");
    }

    #[test]
    fn drive_io_waking_late_or_skipping_periods_is_a_stall() {
        let mut r = run(100);
        // Cycle 60 is due 5 ms after cycle 59 was: ten periods skipped.
        let s = r.states.get_mut(&60).unwrap();
        s.due_ns += 4_500_000;
        s.t_ns += 4_500_000;
        let found = host_stall(&r, 0, 99, None, 2_000_000, T).expect("skipped periods");
        assert_eq!((found.seq, found.role), (60, Role::DriveIo));
        assert!((found.late_ms - 4.5).abs() < 1e-9, "{found}");
    }
}
