//! An application on a running stack through `sea-client`: it streams
//! force, impedance, hold and disable references to the axis, bad ones are
//! refused with their reason and never applied, and its silence takes up the
//! hold (logged once, no trip). A lockstep stack (its cycles wait for
//! nothing but the processes), one prefix, bounded waits, `sea up` reaps
//! every process.

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sea::record::Frame;
use sea::stack::faults::runs;
use sea_client::{Client, Reference};
use sea_core::msg::{
    CommandMsg, ReferenceMsg, SetpointMsg, StateMsg, StreamMsg, COMMAND_FLAG_DISABLE, SETPOINT_RELEASE,
    SETPOINT_TAKE_BACK, STATE_FLAG_SAFE,
};

use crate::support::{no_files_left, sea_exe, serial};

/// Connect to stack `prefix` once it is up (at most 60 s).
fn connect(prefix: &str, app: &str) -> Client {
    let t0 = Instant::now();
    loop {
        match Client::connect(prefix, app) {
            Ok(c) => return c,
            Err(e) => assert!(t0.elapsed() < Duration::from_secs(60), "the stack did not come up: {e}"),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `sea up --clock lockstep` on sine-1hz, recording into `rec`, until [`interrupt`] (at most 2 min).
fn lockstep_up(prefix: &str, rec: &std::path::Path) -> std::process::Child {
    Command::new(sea_exe())
        .args(["up", "--clock", "lockstep", "--headless", "--duration", "120", "--prefix", prefix])
        .args(["--record", rec.to_str().unwrap(), "--set", "scenario.name=\"sine-1hz\""])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Stop `up` (a `sea up`) as Ctrl-C on its terminal would.
fn interrupt(up: &std::process::Child) {
    // SAFETY: kill() only sends a signal, to a child this test started and has not reaped.
    #[allow(unsafe_code)]
    let sent = unsafe { libc::kill(up.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(sent, 0, "SIGINT to sea up");
}

/// The states and commands of a record of one drive-io run, by cycle.
fn one_run(record: &sea::record::Record) -> (BTreeMap<u64, StateMsg>, BTreeMap<u64, CommandMsg>) {
    let mut all = runs(record);
    assert_eq!(all.len(), 1, "one drive-io run");
    let run = all.remove(0);
    (run.states, run.commands)
}

/// Stream `reference` for `cycles` cycles of the stack, one per state it sees.
fn stream(client: &mut Client, reference: Reference, cycles: u64) -> u64 {
    let first = client.next_state(Duration::from_secs(10)).expect("state")[0].seq;
    let mut last = first;
    while last < first + cycles {
        client.command(0, reference).expect("send");
        last = client.next_state(Duration::from_secs(10)).expect("state")[0].seq;
    }
    last
}

#[test]
fn an_application_streams_force_and_impedance_its_bad_references_are_refused_and_its_silence_holds() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = format!("cl{}", std::process::id());
    let rec = dir.path().join("run.rec");
    let up = lockstep_up(&p, &rec);
    let mut app = connect(&p, "test-app");
    assert_eq!(app.axes(), 1);
    let mut other = Client::connect(&p, "intruder").unwrap();
    // Valid for half a second each: a loaded host's hiccup is no silence.
    app.set_validity(0.5);
    // Force: 5 mN m held for 2000 cycles.
    let force_end = stream(&mut app, Reference::force(0.005), 2000);
    // Bad references: each refused, none applied.
    let bad = [
        Reference::force(f64::NAN),
        Reference::force(1.0),
        Reference::impedance(0.1, -0.01, 0.0),
        Reference::impedance(0.1, 10.0, 0.0),
        Reference::impedance(0.1, 0.01, -1e-4),
        Reference::impedance(0.1, 0.01, 1.0),
        Reference::impedance(f64::INFINITY, 0.01, 0.0),
        Reference::impedance(100.0, 0.01, 0.0),
        Reference::Impedance { q_rad: 0.1, qd_rad_s: 1e4, k_nm_per_rad: 0.01, d_nms_per_rad: 0.0, f_ff_nm: 0.0 },
    ];
    let mut sent = Vec::new();
    for r in bad {
        sent.push(app.command(0, r).unwrap());
    }
    app.command(0, Reference::force(0.005)).unwrap();
    sent.push(other.command(0, Reference::force(0.001)).unwrap());
    assert!(app.command(1, Reference::force(0.001)).is_err(), "an axis the stack does not have");
    // Impedance about 0.2 rad (the link is at its stop near 0; the spring pulls it).
    let impedance_end = stream(&mut app, Reference::impedance(0.2, 0.02, 2e-4), 3000);
    let mut refusals = app.refusals().unwrap();
    refusals.extend(other.refusals().unwrap());
    // Silence: the hold takes over after the validity (0.5 s).
    std::thread::sleep(Duration::from_millis(1500));
    let silent_from = app.next_state(Duration::from_secs(10)).unwrap()[0].seq;
    // Disable, then force again.
    let disable_end = stream(&mut app, Reference::Disable, 400);
    // The operator takes the axis back (the dashboard's `b`): the application is refused until it gives it back.
    let mut op = sea::operator::Operator::connect(&p, &format!("clop{}", std::process::id())).unwrap();
    let take_back = SetpointMsg { scenario: SETPOINT_TAKE_BACK, blend_s: 0.5, ..Default::default() };
    assert_eq!(op.setpoint(take_back, Duration::from_secs(10)).unwrap().accepted, 1);
    app.refusals().unwrap();
    let held_end = stream(&mut app, Reference::force(0.003), 200);
    let held: Vec<_> = app.refusals().unwrap();
    assert!(held.iter().any(|r| r.reason.contains("the operator took the axis back")), "{held:?}");
    let release = SetpointMsg { scenario: SETPOINT_RELEASE, ..Default::default() };
    assert_eq!(op.setpoint(release, Duration::from_secs(10)).unwrap().accepted, 1);
    let back_end = stream(&mut app, Reference::force(0.003), 1000);
    drop(app);
    drop(other);
    // The end of the stream is a silence too (logged before the stop).
    std::thread::sleep(Duration::from_millis(1000));
    interrupt(&up);
    let out = up.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "sea up: {log}");
    no_files_left(&p);

    // Every bad reference refused with its reason.
    for seq in &sent {
        let r = refusals.iter().find(|r| r.seq == *seq);
        assert!(r.is_some(), "reference {seq} not refused: {refusals:?}");
    }
    let reasons: Vec<&str> = refusals.iter().map(|r| r.reason.as_str()).collect();
    for needle in [
        "not finite",
        "supervisor.torque_max_nm",
        "k_max_nm_per_rad",
        "d_max_nms_per_rad",
        "link_position",
        "link_speed_max",
        "owned by application `test-app`",
    ] {
        assert!(reasons.iter().any(|r| r.contains(needle)), "no refusal says {needle:?}: {reasons:?}");
    }
    let record = sea::record::read(&rec).unwrap();
    let (states, commands) = one_run(&record);
    let mut references: Vec<ReferenceMsg> = Vec::new();
    let mut streams: Vec<StreamMsg> = Vec::new();
    for f in &record.frames {
        match f {
            Frame::Reference(r) => references.push(*r),
            Frame::Stream(m) => streams.push(*m),
            _ => {}
        }
    }
    // The references are recorded, the refused ones too (and their answers, as acks).
    for seq in &sent {
        assert!(references.iter().any(|r| r.seq == *seq), "reference {seq} not in the record");
    }
    let answers = record.frames.iter().filter(|f| matches!(f, Frame::Ack(a) if sent.contains(&a.request_id))).count();
    assert_eq!(answers, sent.len(), "every refusal recorded");
    // Force: F_des reached 5 mN m and the spring follows it.
    let c = &commands[&force_end];
    assert!((c.f_des[0] - 0.005).abs() < 1e-6, "F_des {} at the end of the force stream", c.f_des[0]);
    let spring = states[&force_end].truth[4];
    assert!((spring - 0.005).abs() < 3e-4, "spring torque {spring} for 5 mN m");
    // No refused value was ever applied: F_des stayed within the soft force limit.
    let worst = commands.values().map(|c| c.f_des[0].abs()).fold(0.0, f64::max);
    assert!(worst <= 0.02 + 1e-12, "F_des {worst} beyond reference.force_max_nm");
    // Impedance: F_des = K (q_des - q2) + D (0 - q2') through the prefilter, and the link settles near it.
    let s = &states[&impedance_end];
    let expected = 0.02 * (0.2 - s.x[2]) - 2e-4 * s.x[3];
    let f = commands[&impedance_end].f_des[0];
    assert!((f - expected).abs() < 1e-4 + 0.05 * expected.abs(), "impedance F_des {f} vs K (q_des - q2) = {expected}");
    // Each silence (the pause, then the end of the stream) logged once, no
    // trip, and the hold keeps the link where it was.
    assert_eq!(log.matches("application `test-app` silent for").count(), 2, "{log}");
    assert!(log.contains("silent for 500 ms: holding"), "{log}");
    assert!(!log.contains("trip:"), "{log}");
    let q_hold = states[&silent_from].x[2];
    let q_later = states[&(silent_from + 200)].x[2];
    assert!((q_later - q_hold).abs() < 0.05, "held about {q_hold} rad, at {q_later} rad 0.1 s later");
    // What drives the axis, as the dashboard shows it: the application, its rate, the refusals.
    let owned: Vec<&StreamMsg> = streams.iter().filter(|m| m.owner.as_string() == "test-app").collect();
    assert!(!owned.is_empty(), "the stream status names the owner");
    let fastest = owned.iter().map(|m| m.rate_hz).fold(0.0, f64::max);
    assert!(fastest > 100.0, "its reference rate: {fastest} Hz");
    let last = streams.last().unwrap();
    assert!(last.refused >= sent.len() as u64 && !last.first_refusal.as_string().is_empty(), "{last:?}");
    assert!(tui::ui::source_line(Some(owned[owned.len() / 2])).starts_with("source: app `test-app`"));
    // Taken back: the scenario drove the axis (no application's F_des); given back: the application's 3 mN m.
    assert!(streams.iter().any(|m| m.operator == 1), "the stream status says the operator holds the axis");
    assert!((commands[&back_end].f_des[0] - 0.003).abs() < 1e-6, "the application has the axis again");
    assert!(commands[&held_end].f_des[0] != 0.003, "while taken back the application's reference was not applied");
    // Disable: torque off (drive-io's safe state) while asked.
    assert_ne!(commands[&disable_end].flags & COMMAND_FLAG_DISABLE, 0);
    assert_ne!(states[&(disable_end + 1)].flags & STATE_FLAG_SAFE, 0, "the safe state while disabled");
}

/// The `virtual_wall` example of `sea-client`, built by `cargo test` beside this binary.
fn example(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(|deps| deps.parent()).unwrap().join("examples").join(name)
}

/// kill -9 of a client mid-stream: the axis takes up `on_silence` (hold)
/// once its last reference's validity is over, logged once, no trip, no
/// kick; a restarted client takes the axis over again.
#[test]
fn killing_a_client_mid_stream_holds_the_axis_and_a_restarted_client_resumes() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = format!("ck{}", std::process::id());
    let rec = dir.path().join("run.rec");
    let up = lockstep_up(&p, &rec);
    let wall = example("virtual_wall");
    assert!(wall.exists(), "{} (cargo test builds the examples)", wall.display());
    // Watch what drives the axis (the controller's sea/stream).
    let t0 = Instant::now();
    let stack = loop {
        match sea_ipc::Stack::join(&p, &format!("ckwatch{}", std::process::id())) {
            Ok(s) => break s,
            Err(e) => assert!(t0.elapsed() < Duration::from_secs(60), "the stack did not come up: {e}"),
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let streams = stack.receiver::<StreamMsg>(256).unwrap();
    let owned_by = |who: &str| {
        let t0 = Instant::now();
        loop {
            if let Some(m) = streams.try_next().unwrap() {
                if m.owner.as_string() == who {
                    return;
                }
            }
            assert!(t0.elapsed() < Duration::from_secs(60), "the axis never went to `{who}`");
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    let mut first = Command::new(&wall).args(["--prefix", &p]).stderr(Stdio::null()).spawn().unwrap();
    owned_by("virtual-wall");
    std::thread::sleep(Duration::from_millis(500));
    first.kill().unwrap();
    let killed_ns = sea_ipc::clock::now_ns();
    first.wait().unwrap();
    owned_by("");
    let second = Command::new(&wall).args(["--prefix", &p, "--seconds", "1"]).stderr(Stdio::null()).output().unwrap();
    assert!(second.status.success(), "the restarted client: {second:?}");
    std::thread::sleep(Duration::from_millis(500));
    drop(streams);
    drop(stack);
    interrupt(&up);
    let out = up.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "sea up: {log}");
    no_files_left(&p);

    // One line per silence (the kill, then the restarted client's end), each
    // taken up within the validity (200 ms) and a cycle.
    let lines: Vec<&str> = log.lines().filter(|l| l.contains("application `virtual-wall` silent for")).collect();
    assert_eq!(lines.len(), 2, "{log}");
    for l in &lines {
        let ms: f64 = l.split("silent for ").nth(1).and_then(|r| r.split(" ms").next()).unwrap().parse().unwrap();
        assert!((200.0..=201.0).contains(&ms), "taken up after {ms} ms: {l}");
        assert!(l.contains(": holding"), "{l}");
    }
    assert!(!log.contains("trip:"), "no trip: {log}");
    // No kick: around the switch to the hold, the true spring torque follows F_des as before it.
    let record = sea::record::read(&rec).unwrap();
    let (states, commands) = one_run(&record);
    let mut last_ref = 0;
    let mut resumed = false;
    for f in &record.frames {
        match f {
            Frame::Reference(r) if r.t_ns < killed_ns => last_ref = last_ref.max(r.t_ns),
            Frame::Stream(m) if m.t_ns > killed_ns + 300_000_000 && m.owner.as_string() == "virtual-wall" => {
                resumed = true
            }
            _ => {}
        }
    }
    assert!(resumed, "the restarted client took the axis over again");
    let switch = states.values().find(|s| s.t_ns >= last_ref + 200_000_000).expect("the hold's cycle").seq;
    let error = |k: u64| Some((states.get(&k)?.truth[4] - commands.get(&k)?.f_des[0]).abs());
    let before = (switch - 100..switch).filter_map(error).fold(0.0_f64, f64::max);
    let after = (switch..switch + 50).filter_map(error).fold(0.0_f64, f64::max);
    assert!(after - before <= 0.5e-3, "force error {after:e} N m after the switch, {before:e} before");
}
