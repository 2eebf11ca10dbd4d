//! Bad input against the real binaries: refused parameter requests (with the
//! reason published, the previous value kept), a NaN injected into a message
//! (the supervisor trips), e-stop and reset from the `sea` command, an invalid
//! config (one line, no start), and a message layout mismatch (refused at
//! connect). One iceoryx2 prefix per test, bounded waits, processes reaped.

use std::process::Command;
use std::time::Duration;

use sea::operator::Answer;
use sea::stack::faults::{runs, Session, SessionOptions};
use sea_core::msg::{
    Axes, OperatorAction, ParamsMsg, PredictionMsg, Role, StateMsg, PREDICTION_FLAG_VALID, STATE_FLAG_DISABLED,
};
use sea_ipc::services::{IpcError, Stack, Topic, Transported};

use crate::support::{sea_exe, serial, shared};

fn session(name: &str) -> Session {
    let opts = SessionOptions {
        prefix: format!("r{}{name}", std::process::id()),
        sets: vec!["scenario.name=\"sine-1hz\"".into()],
        duration_s: 3.0,
        restart: Vec::new(),
        exe: sea_exe(),
        realtime_setup: false,
    };
    Session::start(&opts).expect("stack starts")
}

const ANSWER: Duration = Duration::from_secs(3);

#[test]
fn out_of_range_parameter_requests_are_refused_everywhere_with_the_reason() {
    let _g = serial();
    let mut s = session("params");
    let c = s.config.clone();
    let ok = ParamsMsg { dob_bandwidth_rad_s: 800.0, poles_rad_s: c.controller.poles_rad_s, ..Default::default() };
    let bad = [
        (ParamsMsg { dob_bandwidth_rad_s: 0.0, ..ok }, "dob_bandwidth_rad_s"),
        (ParamsMsg { dob_bandwidth_rad_s: -5.0, ..ok }, "dob_bandwidth_rad_s"),
        (ParamsMsg { dob_bandwidth_rad_s: f64::NAN, ..ok }, "dob_bandwidth_rad_s"),
        // Beyond what the discrete observer tolerates at 2 kHz (observer.max_gt / T = 2000 rad/s).
        (ParamsMsg { dob_bandwidth_rad_s: 2500.0, ..ok }, "dob_bandwidth_rad_s"),
        (ParamsMsg { poles_rad_s: [-75.0, -75.0, 10.0, -100.0], ..ok }, "poles_rad_s[2]"),
        (ParamsMsg { poles_rad_s: [-75.0, -75.0, -100.0, 0.0], ..ok }, "poles_rad_s[3]"),
    ];
    let op = s.operator();
    for (request, field) in bad {
        let acks = op.params(request, ANSWER).expect("answers");
        assert_eq!(acks.len(), 2, "observer and controller both answer");
        for a in &acks {
            assert_eq!(a.accepted, 0, "{field}: {}", a.text.as_string());
            let why = a.text.as_string();
            assert!(why.starts_with(field) && why.contains("refused: must be"), "{why}");
        }
        let observer = acks.iter().find(|a| a.role == Role::Observer as u32).unwrap();
        assert_eq!(observer.dob_bandwidth_rad_s, c.observer.bandwidth_rad_s, "the previous bandwidth stays");
        let controller = acks.iter().find(|a| a.role == Role::Controller as u32).unwrap();
        assert_eq!(controller.poles_rad_s, c.controller.poles_rad_s, "the previous poles stay");
    }
    // A valid one is applied by both, with the cycle it took effect in.
    let acks = op.params(ok, ANSWER).expect("answers");
    assert!(acks.iter().all(|a| a.accepted == 1), "{acks:?}");
    let observer = acks.iter().find(|a| a.role == Role::Observer as u32).unwrap();
    assert_eq!(observer.dob_bandwidth_rad_s, 800.0);
    let from = observer.seq;
    let (_, record) = s.finish().expect("finish");
    let run = &runs(&record)[0];
    // The observer's predictions carry the bandwidth they were made with: the change from cycle `from` on.
    let predictions: Vec<&PredictionMsg> = run.predictions.values().collect();
    assert!(predictions.iter().all(|p| p.bandwidth_rad_s == if p.seq < from { 500.0 } else { 800.0 }));
    // The stages re-run on the record's inputs, the requests at the cycles the answers name, compute
    // exactly what the processes published.
    let replay = sea::record::replay::replay(&record, 0).unwrap();
    for r in [&replay.observer, &replay.controller] {
        assert!(r.divergence.is_none() && r.compared > from, "{} (change at {from})", sea::record::replay::describe(r));
    }
}

#[test]
fn a_nan_injected_into_a_prediction_trips_the_supervisor_until_reset() {
    let _g = serial();
    let mut s = session("nan");
    let prefix = format!("r{}nan", std::process::id());
    let injector = Stack::join(&prefix, "injector").unwrap();
    let tx = injector.sender::<Axes<PredictionMsg>>().unwrap();
    let seq = s.operator().state(ANSWER).unwrap().expect("a state").seq;
    let poison = PredictionMsg {
        seq,
        flags: PREDICTION_FLAG_VALID,
        dis: [0.0, f64::NAN, 0.0, 0.0],
        bandwidth_rad_s: 500.0,
        ..Default::default()
    };
    tx.send(Axes::one(poison)).unwrap();
    let op = s.operator();
    let tripped = (0..2000).find_map(|_| {
        std::thread::sleep(Duration::from_millis(1));
        op.safety(Duration::ZERO).unwrap().filter(|h| h.enable == 0 && h.trip_code != 0)
    });
    let h = tripped.expect("the supervisor trips");
    assert_eq!(h.trip_code, 1, "{}", h.text.as_string());
    assert_eq!(h.text.as_string(), "non-finite disturbance prediction");
    match op.request(OperatorAction::Reset, ANSWER).unwrap() {
        Answer::Done(h) => {
            assert!(
                h.text.as_string().starts_with("reset: arming"),
                "the NaN is gone: reset accepted: {}",
                h.text.as_string()
            )
        }
        Answer::Refused(why) => panic!("reset refused: {why}"),
    }
    drop(tx);
    drop(injector);
    // The reset arms the stack again: torque once every role has kept its deadlines.
    s.wait_enabled(Duration::from_secs(5)).expect("armed again after the reset");
    std::thread::sleep(Duration::from_millis(200));
    let (_, record) = s.finish().expect("finish");
    let run = &runs(&record)[0];
    // The record shows the trip, the safe state and the recovery.
    let trip_at = run.safeties.iter().find(|h| h.trip_code == 1).expect("trip recorded").seq;
    let disabled: Vec<&StateMsg> =
        run.states.range(trip_at..).map(|(_, s)| s).filter(|s| s.flags & STATE_FLAG_DISABLED != 0).collect();
    assert!(!disabled.is_empty() && disabled.iter().all(|s| s.u_applied_nm == 0.0 || s.seq == trip_at + 1));
    let back = run.safeties.iter().rev().take(100).all(|h| h.enable == 1);
    assert!(back, "enabled again at the end");
}

fn sea(args: &[&str]) -> std::process::Output {
    Command::new(sea_exe()).args(args).output().expect("run sea")
}

#[test]
fn estop_and_reset_from_the_sea_command() {
    let _g = serial();
    let mut s = session("estop");
    let prefix = format!("r{}estop", std::process::id());
    let out = sea(&["estop", "--prefix", &prefix]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("tripped: operator e-stop"));
    assert!(s.operator().safety(ANSWER).unwrap().is_some_and(|h| h.enable == 0 && h.trip_code == 9));
    let out = sea(&["reset", "--prefix", &prefix]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("reset: arming") && said.contains("torque enabled"), "{said}");
    // `sea param` refuses an out-of-range bandwidth with the reason and exit code 1.
    let out = sea(&["param", "--prefix", &prefix, "--dob-bandwidth", "1e9"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stdout).contains("observer: refused: dob_bandwidth_rad_s = 1000000000"));
    // An accepted one: each role says what it applied, in the fields it holds.
    let out = sea(&["param", "--prefix", &prefix, "--dob-bandwidth", "800"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let said = String::from_utf8_lossy(&out.stdout);
    let line =
        |role: &str| said.lines().find(|l| l.starts_with(&format!("{role}: applied at cycle "))).map(str::to_string);
    let observer = line("observer").unwrap_or_else(|| panic!("no observer answer: {said}"));
    assert!(observer.ends_with("(g = 800 rad/s)"), "{observer}");
    let controller = line("controller").unwrap_or_else(|| panic!("no controller answer: {said}"));
    assert!(controller.ends_with("(poles [-75.0, -75.0, -100.0, -100.0], controller dfdob)"), "{controller}");
    drop(s);
}

#[test]
fn an_invalid_config_refuses_to_start_with_one_line() {
    let _g = shared();
    for role in ["drive-io", "observer", "controller", "supervisor"] {
        let out = Command::new(sea_exe())
            .args(["node", role, "--prefix", "badcfg", "--set", "supervisor.torque_max_nm=-1"])
            .output()
            .expect("run");
        assert_eq!(out.status.code(), Some(2), "{role}");
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{role}: {err}");
        assert!(lines[0].contains("`supervisor.torque_max_nm` = -1 is out of range"), "{}", lines[0]);
    }
}

#[test]
fn a_binary_with_another_message_layout_is_refused_at_connect() {
    let _g = shared();
    let prefix = format!("r{}layout", std::process::id());
    // A service `sea/state` created with another layout stands for an older binary.
    use iceoryx2::prelude::ZeroCopySend;
    #[derive(Debug, Clone, Copy, ZeroCopySend)]
    #[repr(C)]
    struct OlderState {
        seq: u64,
        x: [f64; 2],
    }
    impl Transported for OlderState {
        const TOPIC: Topic = Topic::State;
    }
    let other = Stack::join(&prefix, "older").unwrap();
    let _wrong = other.sender::<OlderState>().unwrap();
    let me = Stack::join(&prefix, "newer").unwrap();
    match me.receiver::<Axes<StateMsg>>(4) {
        Err(IpcError::Incompatible { topic, .. }) => assert_eq!(topic, "sea/state"),
        other => panic!("expected a layout refusal, got {:?}", other.map(|_| ())),
    }
    // The real observer refuses to start with one clear line.
    let out = Command::new(sea_exe()).args(["node", "observer", "--prefix", &prefix]).output().expect("run observer");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("another message layout") && err.lines().count() == 1, "{err}");
    drop(_wrong);
    drop(other);
    drop(me);
    sea::stack::remove_stack_files(&prefix);
}
