//! Fault injection with the real binaries: SIGKILL (death) and SIGSTOP
//! (a hang, longer than every budget) of each process during a realtime
//! run, then SIGCONT or `sea up`'s restart and an operator reset; and short
//! SIGSTOPs (stalls within the budgets) of every process in one run. Each
//! reaction is checked in cycles from the record, with the torque bound,
//! the recovery, the kick and the record's completeness. One iceoryx2
//! prefix per test, every wait bounded, every process reaped by `sea up`.
//! The stacks run one at a time (they are timing-sensitive on two CPUs).
//!
//! Stated bounds (cycles from the faulted process's last message):
//! - controller: drive-io runs on its horizon for `drive.command_budget_cycles`,
//!   then the safe state (bound: budget + 1); the supervisor flags it after
//!   `supervisor.stale_cycles` and trips beyond the budget;
//! - supervisor: drive-io's lease (`supervisor.lease_cycles`) runs out:
//!   disabled within lease + 1 cycles of its last heartbeat;
//! - observer (policy `trip`): flagged after `stale_cycles`, the trip beyond
//!   `supervisor.observer_budget_cycles` (the controller covers for it
//!   meanwhile), the safe state a few cycles later; (policy `continue`):
//!   no trip, flagged as degraded, the controller runs on without estimates
//!   (a deflection controller) and the force error grows by less than
//!   2 mN m at the switch;
//! - drive-io: flagged by the wall clock after `stale_cycles` (a timing
//!   figure; the test checks that it is flagged), and no command is
//!   published for a cycle that was never sampled;
//! - a hang longer than the budget trips, and the trip says the process
//!   woke late once it is back;
//! - a stall within the budget: no safe state, no trip, a small error;
//! - |applied torque| never above `drive.torque_limit_nm`;
//! - after recovery and reset: torque back with a force kick below 0.5 mN m
//!   (the error growth over 25 ms beyond the error at that instant and the
//!   ringing the spring was already in, see `sea::stack::faults::KillReport`).

use std::time::Duration;

use sea::record::trips::trips;
use sea::stack::faults::{
    analyse, degraded_after, error_growth_from, own_trip, reaction_cycles, runs, Kill, KillReport, Run, Session,
    SessionOptions,
};
use sea::stack::host_stall::host_stall;
use sea_core::msg::{Role, SafetyMsg, StateMsg, STATE_FLAG_DISABLED, STATE_FLAG_SAFE};
use sea_core::Config;

use crate::support::{sea_exe, serial};

const KICK_BOUND_NM: f64 = 0.5e-3;
/// A hang: longer than every budget (12 ms) by far.
const HANG: Duration = Duration::from_millis(300);

/// How a test faults its process.
#[derive(Clone, Copy)]
enum How {
    Kill,
    Hang,
}

fn session(name: &str, restart: Vec<Role>, extra: &[&str]) -> Session {
    let mut sets = vec!["scenario.name=\"sine-1hz\"".to_string()];
    sets.extend(extra.iter().map(|s| s.to_string()));
    let opts = SessionOptions {
        prefix: format!("f{}{name}", std::process::id()),
        sets,
        // An upper bound: the test stops the stack when it is done (arming
        // again after a trip of the host's can take seconds on a loaded host).
        duration_s: 60.0,
        restart,
        exe: sea_exe(),
        realtime_setup: false,
    };
    Session::start(&opts).expect("stack starts")
}

fn check_torque_bound(all: &[Run], config: &Config) {
    let limit = config.drive.torque_limit_nm;
    for r in all {
        let worst = r.states.values().map(|s: &StateMsg| s.u_applied_nm.abs()).fold(0.0, f64::max);
        assert!(worst <= limit + 1e-12, "|u| {worst} above the clamp {limit}");
    }
}

/// Run a stack on sine-1hz, fault `role` once it tracks, recover, reset, and analyse.
fn fault_once(name: &str, role: Role, how: How, extra: &[&str]) -> (KillReport, Run, Config, Kill) {
    let _guard = serial();
    let restart = match how {
        How::Kill => vec![role],
        How::Hang => vec![],
    };
    let mut session = session(name, restart, extra);
    std::thread::sleep(Duration::from_millis(800));
    let kill = match how {
        How::Kill => session.kill(role),
        How::Hang => session.stop(role, HANG),
    }
    .expect("fault");
    if matches!(how, How::Hang) {
        // An operator reads the reason before resetting: the process is back and has said how late it woke.
        std::thread::sleep(Duration::from_millis(100));
    }
    session.recover(&kill, Duration::from_secs(10)).expect("recovers");
    std::thread::sleep(Duration::from_millis(600));
    let config = session.config.clone();
    let session_resets = session.host_resets.clone();
    let (outcome, record) = session.finish().expect("finish");
    match how {
        How::Kill => {
            assert_eq!(outcome.restarts.len(), 1, "one restart: {:?}", outcome.restarts);
            assert_eq!(outcome.restarts[0].1, Some(-9), "killed by SIGKILL");
        }
        How::Hang => assert!(outcome.restarts.is_empty(), "a hang is not a death: {:?}", outcome.restarts),
    }
    assert!(outcome.clean(), "every process (after the restart) exits 0: {:?}", outcome.exits);
    let all = runs(&record);
    let report = analyse(&all, &kill, &config).expect("analysis");
    eprintln!("{name}: {kill:?} {report:?}");
    if report.recovery_ms.is_none() {
        // What the supervisor said from the fault on (every 10th heartbeat), to see why.
        let beats = record.frames.iter().filter_map(|f| match f {
            sea::record::Frame::Safety(h) if h.t_ns + 5_000_000 > kill.t_ns => Some(*h),
            _ => None,
        });
        for h in beats.step_by(10).take(60) {
            let t = (h.t_ns as f64 - kill.t_ns as f64) / 1e6;
            eprintln!(
                "  {t:8.2} ms: heartbeat {} enable {} trip {} silent {} operator {}:{} text {}",
                h.seq,
                h.enable,
                h.trip_code,
                h.silent_cycles,
                h.operator_request_id,
                h.operator_result,
                h.text.as_string()
            );
        }
    }
    check_torque_bound(&all, &config);
    assert_eq!(report.lost_messages, 0, "the record lost survivors' messages: {:?}", report.lost);
    assert_no_unexplained_trip(&all, &kill, report.last_seq, &config);
    if !session_resets.is_empty() {
        eprintln!("{name}: explained trips of the host's reset before the fault: {session_resets:?}");
    }
    (report, all[kill.run].clone(), config, kill)
}

/// The stack's guarantee on any host: every trip is explained by a measured
/// stall beyond its budget, but the fault's own from its last message on.
fn assert_no_unexplained_trip(all: &[Run], kill: &Kill, last_seq: u64, config: &Config) {
    for (i, run) in all.iter().enumerate() {
        for t in trips(&run.safeties, config.timing.sample_period_s) {
            let own = i >= kill.run && (i > kill.run || t.seq >= last_seq) && own_trip(&t, kill.role);
            assert!(t.explained || own, "an unexplained trip that is not the fault's: {t:?}");
        }
    }
}

/// The fault's timing bounds are judged only where the host did not stall
/// another role or trip meanwhile (on such a run they measure the host).
fn judged(r: &KillReport, name: &str) -> bool {
    let why = r.disturbed();
    if let Some(why) = &why {
        eprintln!("{name}: the reaction's bounds are not judged on this run: {why}");
    }
    why.is_none()
}

fn assert_recovered(r: &KillReport) {
    let kick = r.kick_nm.expect("torque came back");
    match r.kick_host_stall {
        None => assert!(kick <= KICK_BOUND_NM, "force kick {kick} N m after the recovery"),
        Some(s) => eprintln!("force kick {kick} N m not judged: {s} within its window"),
    }
    assert!(r.recovery_ms.is_some(), "recovery measured");
}

/// A silence trip of `role` latched from its last message (cycle `last_seq`)
/// on, and once the process was back it said how late it woke.
fn assert_silence_explained(run: &Run, role: Role, last_seq: u64) {
    // The fault's own trip (an explained one of the host's before it may name the role too).
    let own = |h: &&SafetyMsg| h.trip_code == 7 && h.trip_seq >= last_seq;
    let mut texts: Vec<String> = run.safeties.iter().filter(own).map(|h| h.text.as_string()).collect();
    texts.dedup();
    let name = role.name();
    assert!(texts.iter().any(|t| t.starts_with(&format!("{name} silent for"))), "silence trip of {name}: {texts:?}");
    assert!(texts.iter().any(|t| t.contains("woke") && t.contains("ms late")), "the trip says it woke late: {texts:?}");
}

fn controller_reaction(how: How, name: &str) {
    let (r, run, c, _) = fault_once(name, Role::Controller, how, &[]);
    r.safe_cycles.expect("safe state reached");
    if judged(&r, name) {
        controller_bounds(&r, &run, &c);
        if matches!(how, How::Hang) {
            assert_silence_explained(&run, Role::Controller, r.last_seq);
        }
    }
    assert_recovered(&r);
}

/// The controller's bounds: the safe state after its budget on the horizon, detected in time.
fn controller_bounds(r: &KillReport, run: &Run, c: &Config) {
    let budget = u64::from(c.drive.command_budget_cycles);
    let safe = r.safe_cycles.expect("safe state reached");
    assert!(safe <= budget + 1, "safe after {safe} cycles (bound {})", budget + 1);
    // The budget on the horizon, counted from the last command drive-io
    // applied (the killed controller's last one may itself have come too
    // late); one cycle less when the signal fell between that command and its
    // horizon (drive-io then runs on the horizon before, which ends a cycle earlier).
    let first_safe = r.last_seq + safe;
    let (&applied, _) = run
        .states
        .range(..=first_safe)
        .rev()
        .find(|(_, s)| s.flags & sea_core::msg::STATE_FLAG_FALLBACK == 0)
        .expect("a period with its command");
    let covered = first_safe - (applied - 1);
    assert!(covered == budget + 1 || covered == budget, "the horizon covered {covered} cycles (budget {budget})");
    let detect = r.detect_cycles.expect("the supervisor noticed");
    assert!(detect <= u64::from(c.supervisor.stale_cycles) + 2, "detected after {detect} cycles");
}

fn supervisor_reaction(how: How, name: &str) {
    let (r, run, c, _) = fault_once(name, Role::Supervisor, how, &[]);
    let bound = u64::from(c.supervisor.lease_cycles) + 1;
    let safe = r.safe_cycles.expect("safe state reached");
    if judged(&r, name) {
        assert!(safe <= bound, "safe after {safe} cycles (bound {bound})");
    }
    // It was the lease running out, not a missing command.
    let first_disabled = run.states.range(r.last_seq + 1..).find(|(_, s)| s.flags & STATE_FLAG_DISABLED != 0);
    assert!(first_disabled.is_some(), "drive-io flags the missing lease");
    if matches!(how, How::Kill) {
        // A restarted supervisor starts tripped (the cycles before it were unsupervised).
        assert!(run.safeties.iter().any(|h| h.seq > r.last_seq && h.trip_code == 11), "started-mid-run trip");
    }
    assert_recovered(&r);
}

fn observer_reaction(how: How, name: &str) {
    let (r, run, c, _) = fault_once(name, Role::Observer, how, &[]);
    r.safe_cycles.expect("safe state reached");
    if judged(&r, name) {
        observer_bounds(&r, &run, &c);
        if matches!(how, How::Hang) {
            assert_silence_explained(&run, Role::Observer, r.last_seq);
        }
    }
    assert_recovered(&r);
}

/// The observer's bounds: detected in time, the trip beyond its budget, the safe state after it.
fn observer_bounds(r: &KillReport, run: &Run, c: &Config) {
    let detect = r.detect_cycles.expect("the supervisor noticed");
    assert!(detect <= u64::from(c.supervisor.stale_cycles) + 2, "detected after {detect} cycles");
    // The trip latches on the cycle count (beyond the budget); drive-io is
    // disabled when that heartbeat reaches it, at the latest when the lease of
    // the last enabling one runs out (the supervisor may answer late).
    let budget = u64::from(c.supervisor.observer_budget_cycles);
    // (From the last prediction the record has: one the supervisor never got,
    // its delivery cut by the signal, makes it one less.)
    let trip = run
        .safeties
        .iter()
        .find(|h| h.trip_code == 7 && h.trip_seq >= r.last_seq && h.text.as_string().starts_with("observer"))
        .expect("silence trip");
    let tripped_after = trip.trip_seq.saturating_sub(r.last_seq);
    assert!(
        tripped_after >= budget && tripped_after <= budget + 2,
        "tripped after {tripped_after} cycles (budget {budget})"
    );
    let safe = r.safe_cycles.expect("safe state reached");
    let bound = tripped_after + u64::from(c.supervisor.lease_cycles) + 1;
    assert!(safe > budget && safe <= bound, "safe after {safe} cycles (bound {bound})");
}

fn drive_io_reaction(how: How, name: &str) {
    let (r, run, _, kill) = fault_once(name, Role::DriveIo, how, &[]);

    // drive-io's silence is measured on the wall clock, so how soon it is
    // flagged is a timing figure (`sea bench faults`): the test asserts that it is.
    r.detect_cycles.expect("the supervisor noticed");
    assert_eq!(r.commands_without_state, 0, "commands for cycles that were never sampled");
    if matches!(how, How::Hang) {
        if judged(&r, name) {
            assert_silence_explained(&run, Role::DriveIo, r.last_seq);
        }
        // The hang froze the simulated plant: drive-io goes on from where it stopped.
        assert!(run.states.range(kill.seq_at_kill..).count() > 1000, "drive-io went on after the hang");
    }
    assert_recovered(&r);
}

#[test]
fn killing_the_controller_runs_the_horizon_for_its_budget_then_the_safe_state() {
    controller_reaction(How::Kill, "ctl");
}

#[test]
fn a_hung_controller_is_caught_after_its_budget_and_explained() {
    controller_reaction(How::Hang, "ctlh");
}

#[test]
fn killing_the_supervisor_ends_the_lease() {
    supervisor_reaction(How::Kill, "sup");
}

#[test]
fn a_hung_supervisor_ends_the_lease() {
    supervisor_reaction(How::Hang, "suph");
}

#[test]
fn killing_the_observer_trips_by_default_after_its_budget() {
    observer_reaction(How::Kill, "obs");
}

#[test]
fn a_hung_observer_trips_after_its_budget_and_is_explained() {
    observer_reaction(How::Hang, "obsh");
}

#[test]
fn killing_the_observer_with_policy_continue_keeps_tracking_without_a_kick() {
    let (r, run, config, _) = fault_once("obsc", Role::Observer, How::Kill, &["supervisor.observer_loss=\"continue\""]);
    assert!(degraded_after(&run, r.last_seq), "the supervisor flags degraded operation");
    // No trip of the observer's (any other is the host's, explained: see fault_once).
    let own = trips(&run.safeties, config.timing.sample_period_s).into_iter().find(|t| own_trip(t, Role::Observer));
    assert!(own.is_none(), "no trip with policy continue: {own:?} (the observer's last prediction {})", r.last_seq);
    let kick = r.kick_nm.expect("kick measured");
    match (r.disturbed(), r.kick_host_stall) {
        (None, None) => assert!(kick <= 2e-3, "force kick {kick} N m when the observer was lost"),
        (why, stall) => eprintln!("force kick {kick} N m not judged: {why:?} {stall:?}"),
    }
    assert!(
        run.commands.range(r.last_seq + 1..).any(|(_, c)| c.flags & sea_core::msg::COMMAND_FLAG_NO_ESTIMATE != 0),
        "commands flagged as running without an estimate"
    );
}

#[test]
fn killing_drive_io_is_noticed_and_nothing_else_commands_torque() {
    drive_io_reaction(How::Kill, "drv");
}

#[test]
fn a_hung_drive_io_is_caught_and_explained() {
    drive_io_reaction(How::Hang, "drvh");
}

/// A stall of each process in turn, shorter than every budget: no safe
/// state, no trip, and a force error that stays small.
#[test]
fn stalls_within_the_budgets_cost_no_safe_state_and_no_trip() {
    let _guard = serial();
    let mut s = session("stall", vec![], &[]);
    let config = s.config.clone();
    let budget = [
        config.drive.command_budget_cycles,
        config.supervisor.lease_cycles,
        config.supervisor.observer_budget_cycles,
        config.supervisor.drive_io_budget_cycles,
    ]
    .into_iter()
    .min()
    .unwrap();
    // A sixth of the smallest budget (2 ms at the defaults): what the test's own
    // sleep may overshoot by on this VM must not push it over.
    let stall = Duration::from_secs_f64(f64::from(budget) * config.timing.sample_period_s / 6.0);
    let mut faults = Vec::new();
    std::thread::sleep(Duration::from_millis(600));
    for role in [Role::Controller, Role::Supervisor, Role::Observer, Role::DriveIo] {
        faults.push(s.stop(role, stall).expect("stall"));
        std::thread::sleep(Duration::from_millis(400));
    }
    let resets = s.host_resets.clone();
    let (outcome, record) = s.finish().expect("finish");
    assert!(outcome.clean(), "{:?}", outcome.exits);
    let all = runs(&record);
    assert_eq!(all.len(), 1, "drive-io never restarted");
    let run = &all[0];
    check_torque_bound(&all, &config);
    // How long each process really stood still (the test's sleep can overshoot).
    let stood: Vec<String> = faults
        .iter()
        .map(|f| format!("{} {:.1} ms", f.role.name(), (f.resumed_ns.unwrap_or(f.t_ns) - f.t_ns) as f64 / 1e6))
        .collect();
    eprintln!("stalls: {stood:?}");
    // A stall within its budget never trips; a stall of the host's beyond a
    // budget may, and then says so.
    for t in trips(&run.safeties, config.timing.sample_period_s) {
        assert!(t.explained, "a trip the stalls within the budgets cannot explain: {t:?} (stalls {stood:?})");
    }
    if !resets.is_empty() {
        eprintln!("explained trips of the host's reset before a stall: {resets:?}");
    }
    // Each stall where the host held up no other role and tripped nothing:
    // no period in the safe state, and a small force error.
    let mut judged = 0;
    for f in &faults {
        let r = analyse(&all, f, &config).expect("analysis");
        eprintln!("stall {:?}: {r:?}", f.role);
        assert_eq!(r.lost_messages, 0, "the record lost survivors' messages: {:?}", r.lost);
        if let Some(why) = r.disturbed() {
            eprintln!("  {}: not judged: {why}", f.role.name());
            continue;
        }
        judged += 1;
        let window = r.last_seq.saturating_sub(20)..=r.last_seq + reaction_cycles(&config, f.role);
        let safe = run.states.range(window.clone()).filter(|(_, s)| s.flags & STATE_FLAG_SAFE != 0).count();
        assert_eq!(safe, 0, "{}: periods in the safe state in cycles {window:?}", f.role.name());
        let growth = error_growth_from(run, r.last_seq, &config).expect("error measured");
        assert!(growth <= 1e-3, "{}: force error grew {growth} N m during the stall", f.role.name());
    }
    eprintln!("{judged} of {} stalls judged", faults.len());
}

/// The impact after a long hang: the observer stopped for 1 s, the
/// supervisor's trip, the link drifting free in the safe state; the reset's
/// resume blend then drives it into the metal stop at about 10 rad/s. The
/// command stays off the torque clamp and the force error bounded (before
/// the controller capped the feed-forward's share of following the link,
/// u went from -30 to +28 mN m within 3 ms here; measured now: 11-22 mN m,
/// 1.2-3.6 mN m). The same case in-process: tests/degradation.rs.
#[test]
fn the_resume_after_a_long_observer_hang_meets_the_metal_stop_off_the_torque_clamp() {
    let _guard = serial();
    let mut session = session("impact", vec![], &[]);
    std::thread::sleep(Duration::from_millis(1200));
    let kill = session.stop(Role::Observer, Duration::from_secs(1)).expect("fault");
    std::thread::sleep(Duration::from_millis(100));
    session.recover(&kill, Duration::from_secs(10)).expect("recovers");
    std::thread::sleep(Duration::from_millis(500));
    let config = session.config.clone();
    let (outcome, record) = session.finish().expect("finish");
    assert!(outcome.clean(), "every process exits 0: {:?}", outcome.exits);
    let all = runs(&record);
    check_torque_bound(&all, &config);
    let run = &all[kill.run];
    let safe = |s: &StateMsg| s.flags & (STATE_FLAG_SAFE | STATE_FLAG_DISABLED) != 0;
    let tripped = run.states.range(kill.seq_at_kill..).find(|(_, s)| safe(s)).map(|(k, _)| *k).expect("the hang trips");
    let back = run.states.range(tripped..).find(|(_, s)| !safe(s)).map(|(k, _)| *k).expect("torque comes back");
    let after: Vec<&StateMsg> = run.states.range(back..back + 800).map(|(_, s)| s).collect();
    let stop = config.plant.environment.metal_q2_rad;
    let fastest = after.iter().map(|s| s.truth[3]).fold(0.0, f64::max);
    assert!(after.iter().any(|s| s.truth[2] > stop), "the link reaches the metal stop (at {fastest:.1} rad/s)");
    for t in trips(&run.safeties, config.timing.sample_period_s) {
        assert!(t.explained, "every trip explained (the hang's says how late the observer woke): {t:?}");
    }
    let u = after.iter().map(|s| s.u_applied_nm.abs()).fold(0.0, f64::max);
    eprintln!("impact at {fastest:.1} rad/s: max |u| {:.1} mN m", u * 1e3);
    // The figures below are the controller's at the impact, judged only when
    // the host held no role up meanwhile (a late prediction at the impact is
    // extrapolated, and a long one is the host's figure, not the controller's).
    let stale_ns = u64::from(config.supervisor.stale_cycles) * config.timing.period_ns();
    let period_ns = config.timing.period_ns();
    match host_stall(run, back, back + 800, None, stale_ns, period_ns) {
        Some(stall) => eprintln!("the impact's figures are not judged on this run: {stall}"),
        None => impact_figures(&after, run, &config, fastest, u),
    }
}

/// The controller's figures at the impact: off the torque clamp, and a force
/// error below the overshoot of a spring taking the impact alone.
fn impact_figures(after: &[&StateMsg], run: &Run, config: &Config, fastest: f64, u: f64) {
    assert!(u <= 0.85 * config.controller.u_max_nm, "max |u| {u:e} N m after the reset");
    let error = after
        .iter()
        .filter_map(|s| run.commands.get(&s.seq).map(|c| (s.truth[4] - c.f_des[0]).abs()))
        .fold(0.0, f64::max);
    // A spring taking the impact alone (the motor not reacting) overshoots by the
    // motor's momentum, v sqrt(m1 k): 5.8 mN m at 10.5 rad/s. The controller must
    // not do worse; how much better depends on the realtime run (a late prediction
    // at the impact is extrapolated): measured 1.2-3.6 mN m at 7.7-10.6 rad/s,
    // 0.42-0.69 of it, in process 1.6 mN m.
    let m = &config.nominal;
    let unreacted = fastest * (m.m1_kgm2 * m.k_nm_per_rad).sqrt();
    eprintln!("force error {:.2} mN m, {:.2} of the unreacted overshoot", error * 1e3, error / unreacted);
    assert!(error <= unreacted, "force error {error:e} N m after the reset ({unreacted:e} unreacted)");
}
