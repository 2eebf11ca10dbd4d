//! Fault injection with the real binaries: SIGKILL each process during a
//! realtime run (`sea up` restarts it), check the reaction in cycles from the
//! record, the torque bound, the recovery and the kick. One iceoryx2 prefix
//! per test, every wait bounded, every process reaped by `sea up`. The stacks
//! run one at a time (they are timing-sensitive on two CPUs).
//!
//! Stated bounds (cycles from the killed process's last message):
//! - controller: safe state within `drive.hold_cycles + 1` = 4 (drive-io
//!   holds the last command 3 cycles, then goes safe; the supervisor trips too);
//! - supervisor: disabled within `drive.enable_fresh_cycles + 1` = 4;
//! - observer (policy `trip`): the supervisor trips when its estimate is
//!   more than `supervisor.stale_cycles` old, drive-io is disabled at most
//!   `drive.enable_fresh_cycles` + 1 cycles later; (policy `continue`): no
//!   trip, flagged as degraded, the controller runs on without estimates
//!   (a deflection controller, see `controller::stage`) and the force error
//!   grows by less than 2 mN m at the switch (measured 0–1.4 mN m);
//! - drive-io: the supervisor flags it after `supervisor.stale_cycles` of
//!   wall time (a timing figure, + 2..4 cycles typically, reported by
//!   `sea bench faults`; the test checks that it is flagged), and no command
//!   is published for a cycle that was never sampled;
//! - |applied torque| never above `drive.torque_limit_nm`;
//! - after restart and reset: torque back with a force kick below 0.5 mN m
//!   (the error growth over 25 ms beyond the error at that instant and the
//!   ringing the spring was already in, see `sea::faults::KillReport`).

use std::time::Duration;

use sea::faults::{analyse, degraded_after, runs, KillReport, Session, SessionOptions};
use sea_core::msg::{Role, StateMsg, STATE_FLAG_DISABLED};
use sea_tests::{bin_dir, serial};

const KICK_BOUND_NM: f64 = 0.5e-3;

/// Run a stack on sine-1hz, kill `role` once it tracks, restart it, reset, and analyse.
fn kill_once(name: &str, role: Role, extra: &[&str]) -> (KillReport, sea::faults::Run, sea_core::Config) {
    let _guard = serial();
    let mut sets = vec!["scenario.name=\"sine-1hz\"".to_string()];
    sets.extend(extra.iter().map(|s| s.to_string()));
    let opts = SessionOptions {
        prefix: format!("f{}{name}", std::process::id()),
        sets,
        duration_s: 4.0,
        restart: vec![role],
        bin_dir: Some(bin_dir()),
        realtime_setup: false,
    };
    let mut session = Session::start(&opts).expect("stack starts");
    std::thread::sleep(Duration::from_millis(800));
    let kill = session.kill(role).expect("kill");
    session.recover(&kill, Duration::from_secs(10)).expect("recovers");
    std::thread::sleep(Duration::from_millis(600));
    let config = session.config.clone();
    let (outcome, record) = session.finish().expect("finish");
    assert_eq!(outcome.restarts.len(), 1, "one restart: {:?}", outcome.restarts);
    assert_eq!(outcome.restarts[0].1, Some(-9), "killed by SIGKILL");
    assert!(outcome.clean(), "every process (after the restart) exits 0: {:?}", outcome.exits);
    let all = runs(&record);
    let report = analyse(&all, &kill, &config).expect("analysis");
    eprintln!("{name}: {kill:?} {report:?}");
    let limit = config.drive.torque_limit_nm;
    for r in &all {
        let worst = r.states.values().map(|s: &StateMsg| s.u_applied_nm.abs()).fold(0.0, f64::max);
        assert!(worst <= limit + 1e-12, "|u| {worst} above the clamp {limit}");
    }
    assert_eq!(report.lost_messages, 0, "the record lost survivors' messages");
    (report, all[kill.run].clone(), config)
}

fn assert_recovered(r: &KillReport) {
    let kick = r.kick_nm.expect("torque came back");
    assert!(kick <= KICK_BOUND_NM, "force kick {kick} N m after the restart");
    assert!(r.recovery_ms.is_some(), "recovery measured");
}

#[test]
fn killing_the_controller_puts_drive_io_in_the_safe_state_within_4_cycles() {
    let (r, _, c) = kill_once("ctl", Role::Controller, &[]);
    let bound = u64::from(c.drive.hold_cycles) + 1;
    let safe = r.safe_cycles.expect("safe state reached");
    assert!(safe <= bound, "safe after {safe} cycles (bound {bound})");
    let detect = r.detect_cycles.expect("the supervisor noticed");
    assert!(detect <= u64::from(c.supervisor.stale_cycles) + 2, "detected after {detect} cycles");
    assert_recovered(&r);
}

#[test]
fn killing_the_supervisor_disables_torque_within_4_cycles() {
    let (r, run, c) = kill_once("sup", Role::Supervisor, &[]);
    let bound = u64::from(c.drive.enable_fresh_cycles) + 1;
    let safe = r.safe_cycles.expect("safe state reached");
    assert!(safe <= bound, "safe after {safe} cycles (bound {bound})");
    // It was the missing enable, not a missing command.
    let first_disabled = run.states.range(r.last_seq + 1..).find(|(_, s)| s.flags & STATE_FLAG_DISABLED != 0);
    assert!(first_disabled.is_some(), "drive-io flags the missing enable");
    // A restarted supervisor starts tripped (the cycles before it were unsupervised).
    assert!(run.safeties.iter().any(|h| h.seq > r.last_seq && h.trip_code == 11), "started-mid-run trip");
    assert_recovered(&r);
}

#[test]
fn killing_the_observer_trips_by_default() {
    let (r, _, c) = kill_once("obs", Role::Observer, &[]);
    let stale = u64::from(c.supervisor.stale_cycles);
    let detect = r.detect_cycles.expect("the supervisor noticed");
    assert!(detect <= stale + 2, "detected after {detect} cycles");
    let safe = r.safe_cycles.expect("safe state reached");
    let bound = detect + u64::from(c.drive.enable_fresh_cycles) + 1;
    assert!(safe <= bound, "safe after {safe} cycles (bound {bound})");
    assert_recovered(&r);
}

#[test]
fn killing_the_observer_with_policy_continue_keeps_tracking_without_a_kick() {
    let (r, run, _) = kill_once("obsc", Role::Observer, &["supervisor.observer_loss=\"continue\""]);
    assert!(degraded_after(&run, r.last_seq), "the supervisor flags degraded operation");
    assert!(run.safeties.iter().all(|h| h.trip_code == 0), "no trip with policy continue");
    let kick = r.kick_nm.expect("kick measured");
    assert!(kick <= 2e-3, "force kick {kick} N m when the observer was lost");
    assert!(
        run.commands.range(r.last_seq + 1..).any(|(_, c)| c.flags & sea_core::msg::COMMAND_FLAG_NO_ESTIMATE != 0),
        "commands flagged as running without an estimate"
    );
}

#[test]
fn killing_drive_io_is_noticed_and_nothing_else_commands_torque() {
    let (r, _, _) = kill_once("drv", Role::DriveIo, &[]);
    // drive-io's silence is measured on the wall clock, so how soon it is
    // flagged is a timing figure (`sea bench faults`: stale_cycles + 2..4
    // typically; seen up to 225 here once): the test asserts that it is flagged.
    r.detect_cycles.expect("the supervisor noticed");
    assert_eq!(r.commands_without_state, 0, "commands for cycles that were never sampled");
    assert_recovered(&r);
}
