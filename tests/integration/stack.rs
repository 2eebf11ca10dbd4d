//! Cross-process tests: the real binaries, one iceoryx2 prefix per test,
//! every wait bounded, every process reaped (by `sea up`, which these tests drive).

use std::path::Path;
use std::process::{Command, Output};

use sea::record::trips::trips;
use sea::stack::armed::keep_armed;

use crate::support::{no_files_left, sea_exe, serial, watch};

fn sea(args: &[&str]) -> Output {
    let out = Command::new(sea_exe()).args(args).output().expect("run sea");
    assert!(
        out.status.success(),
        "sea {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn prefix(name: &str) -> String {
    format!("t{}{name}", std::process::id())
}

fn rms_error(csv: &Path) -> (usize, f64) {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut n = 0;
    let mut sum = 0.0;
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').take(3).map(|f| f.parse().unwrap()).collect();
        sum += (v[1] - v[2]).powi(2);
        n += 1;
    }
    (n, (sum / n.max(1) as f64).sqrt())
}

#[test]
fn lockstep_stack_reproduces_the_in_process_trace_bit_for_bit() {
    let _one_at_a_time = serial();
    // With either observer (the ESO's state estimate goes through the prediction too).
    for kind in ["dob", "eso"] {
        let dir = tempfile::tempdir().unwrap();
        let p = prefix(&format!("ls{kind}"));
        let rec = dir.path().join("run.rec");
        let csv = dir.path().join("stack.csv");
        let sim = dir.path().join("sim");
        let observer = format!("observer.kind=\"{kind}\"");
        let mut up = vec!["up", "--clock", "lockstep", "--headless", "--duration", "1.5", "--prefix", &p];
        up.extend_from_slice(&[
            "--record",
            rec.to_str().unwrap(),
            "--set",
            "scenario.name=sine-5hz",
            "--set",
            &observer,
        ]);
        sea(&up);
        sea(&["export", rec.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
        let out = sim.to_str().unwrap();
        sea(&["sim", "--duration", "1.5", "--out", out, "--scenario", "sine-5hz", "--set", &observer]);
        let a = std::fs::read(&csv).unwrap();
        let b = std::fs::read(sim.join("trace.csv")).unwrap();
        assert_eq!(rms_error(&csv).0, 3000);
        assert!(a == b, "{kind}: the lockstep trace differs from sea sim");
        no_files_left(&p);
    }
}

/// A realtime run with the default scheduling exits cleanly (every process
/// with status 0) and leaves a complete record: one trace row per cycle, every
/// state answered, and no trip but one explained by a measured stall of the
/// host beyond its budget (on a shared VM a 40 ms stall is beyond every
/// budget but drive-io's; that is the host, not the stack). How well it
/// tracks is a benchmark (`sea bench tracking`), not asserted here.
#[test]
fn a_realtime_run_exits_cleanly_with_a_complete_record() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("rt");
    let rec = dir.path().join("run.rec");
    let csv = dir.path().join("stack.csv");
    // `sea up` exits 0 only if every process exited 0.
    let up = sea(&["up", "--headless", "--duration", "6", "--prefix", &p, "--record", rec.to_str().unwrap()]);
    let out = sea(&["export", rec.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!text.contains("torn"), "record not complete: {text}");
    let record = sea::record::read(&rec).unwrap();
    assert!(record.complete && !record.torn && record.damage.is_empty(), "{}", record.condition());
    // Every trip is a silence or a miss streak the supervisor explained by a
    // stall beyond its budget (the last heartbeat of a latched trip carries
    // the explanation once the stalled process has said how late it woke).
    let log = String::from_utf8_lossy(&up.stderr);
    let beats = heartbeats(&record);
    for (i, h) in beats.iter().enumerate() {
        let ends = beats.get(i + 1).is_none_or(|n| n.trip_code != h.trip_code);
        if h.trip_code != 0 && ends {
            let explained = h.flags & sea_core::msg::SAFETY_FLAG_EXPLAINED != 0;
            assert!(explained, "an unexplained trip at cycle {}: {} (log: {log})", h.trip_seq, h.text.as_string());
        }
    }
    // Torque is enabled only after arming, and never before the controller answered.
    let armed = beats.iter().find(|h| h.enable == 1).map(|h| h.seq).expect("the stack armed");
    let cycles = sea::record::export::cycles(&record);
    let first = *cycles.commands.keys().next().expect("commands");
    let last = *cycles.states.keys().next_back().unwrap();
    let unanswered: Vec<u64> = (first..last).filter(|k| !cycles.commands.contains_key(k)).collect();
    assert!(
        first <= armed && unanswered.is_empty(),
        "first command {first}, armed {armed}, unanswered: {unanswered:?}"
    );
    assert_eq!(last, 12_000, "every cycle ran, and the last state closes the run");
    // What the algorithm says, computed again from the record's inputs: identical.
    let replay = sea(&["replay", rec.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&replay.stdout);
    assert_eq!(said.matches("all identical").count(), 2, "{said}");
    let (n, rt) = rms_error(&csv);
    eprintln!(
        "realtime RMS {rt:.3e} N m over {n} rows, armed at cycle {armed}; {}",
        String::from_utf8_lossy(&out.stderr).trim()
    );
    no_files_left(&p);
}

/// Every heartbeat of a record, in order.
fn heartbeats(record: &sea::record::Record) -> Vec<sea_core::msg::SafetyMsg> {
    record
        .frames
        .iter()
        .filter_map(|f| match f {
            sea::record::Frame::Safety(h) => Some(*h),
            _ => None,
        })
        .collect()
}

/// The processes whose parent is `pid`, with their names as `ps` shows them (/proc/PID/comm).
fn children_names(pid: u32) -> Vec<String> {
    let mut names = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // pid (comm) state ppid ...: the comm may hold spaces, so split after the last ')'.
        let Some((head, rest)) = stat.rsplit_once(')') else { continue };
        let ppid: Option<u32> = rest.split_whitespace().nth(1).and_then(|p| p.parse().ok());
        if ppid == Some(pid) {
            names.push(head.split_once('(').map_or("", |(_, c)| c).to_string());
        }
    }
    names.sort();
    names
}

#[test]
fn a_copied_sea_binary_alone_runs_the_whole_stack_with_named_processes() {
    let _one_at_a_time = serial();
    // An empty folder holding only a copy of the executable, run from there.
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("sea");
    std::fs::copy(sea_exe(), &exe).unwrap();
    let p = prefix("copy");
    let up = Command::new(&exe)
        .current_dir(dir.path())
        .env_remove("SEA_LOG")
        .args(["up", "--headless", "--duration", "1", "--prefix", &p])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Every role is its own process of that one executable, named for `ps` and `top`.
    let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let expected = ["sea-controller", "sea-drive-io", "sea-observer", "sea-supervisor"];
    let mut seen = Vec::new();
    while std::time::Instant::now() < until && seen != expected {
        seen = children_names(up.id());
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = up.wait_with_output().unwrap();
    assert_eq!(seen, expected, "the roles' process names");
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let entries: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(entries, ["sea"], "nothing but the executable in its folder");
    no_files_left(&p);
}

/// Four axes with different plants, observers and gains (the knee a PID, the
/// ankle the ESO with friction, the wrist other poles and noisier encoders).
const ROBOT: &str = r#"
[scenario]
name = "sine-5hz"

[[axis]]
name = "hip"

[[axis]]
name = "knee"
[axis.plant.model]
m2_kgm2 = 6.0e-6
[axis.controller]
kind = "pid"

[[axis]]
name = "ankle"
[axis.observer]
bandwidth_rad_s = 800.0
kind = "eso"
[axis.plant]
coulomb_nm = 0.0005
breakaway_nm = 0.0008

[[axis]]
name = "wrist"
[axis.controller]
poles_rad_s = [-120.0, -120.0, -125.0, -125.0]
[axis.plant.encoder]
noise_std_rad = 4.0e-5
"#;

const AXES: [&str; 4] = ["hip", "knee", "ankle", "wrist"];

/// The config of one axis of [`ROBOT`] alone: the top level with the axis's tables.
fn alone(name: &str) -> String {
    let (top, rest) = ROBOT.split_once("[[axis]]").unwrap();
    let own = rest
        .split("[[axis]]")
        .find(|a| a.trim_start().starts_with(&format!("name = \"{name}\"")))
        .unwrap()
        .lines()
        .skip(2)
        .map(|l| l.replace("[axis.", "["))
        .collect::<Vec<_>>()
        .join("\n");
    format!("{top}\n{own}\n")
}

/// `sea up --clock lockstep` on `robot` for `duration` s, recording into DIR/rec (one record per axis).
fn robot_run(dir: &Path, robot: &str, duration: &str, p: &str) -> std::path::PathBuf {
    let file = dir.join("robot.toml");
    std::fs::write(&file, robot).unwrap();
    let rec = dir.join("rec");
    let (f, r) = (file.to_str().unwrap(), rec.to_str().unwrap());
    sea(&[
        "up",
        "--clock",
        "lockstep",
        "--headless",
        "--duration",
        duration,
        "--prefix",
        p,
        "--config",
        f,
        "--record",
        r,
    ]);
    no_files_left(p);
    rec
}

/// `sea export REC --csv DIR/csv` of a robot's records: the folder of `<axis>.csv`.
fn export_csvs(dir: &Path, rec: &Path) -> std::path::PathBuf {
    let csvs = dir.join("csv");
    sea(&["export", rec.to_str().unwrap(), "--csv", csvs.to_str().unwrap()]);
    csvs
}

#[test]
fn a_lockstep_robot_gives_each_axis_the_trace_of_sea_sim_of_that_axis_alone() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let rec = robot_run(dir.path(), ROBOT, "1", &prefix("robot"));
    let csvs = export_csvs(dir.path(), &rec);
    for name in AXES {
        let csv = csvs.join(format!("{name}.csv"));
        let config = dir.path().join(format!("{name}.toml"));
        std::fs::write(&config, alone(name)).unwrap();
        let out = dir.path().join(name);
        sea(&["sim", "--duration", "1", "--config", config.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(rms_error(&csv).0, 2000, "{name}: one row per cycle");
        let (a, b) = (std::fs::read(&csv).unwrap(), std::fs::read(out.join("trace.csv")).unwrap());
        assert!(a == b, "{name}: the robot's lockstep trace differs from sea sim of the axis alone");
    }
    // The robot's records as one MCAP: channels per axis, the robot's own once.
    let mcap = dir.path().join("robot.mcap");
    sea(&["export", rec.to_str().unwrap(), "--mcap", mcap.to_str().unwrap()]);
    let bytes = std::fs::read(&mcap).unwrap();
    let mut counts = std::collections::BTreeMap::<String, u64>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    for name in AXES {
        let record = sea::record::read(&rec.join(format!("{name}.rec"))).unwrap();
        let states = record.frames.iter().filter(|f| matches!(f, sea::record::Frame::State(_))).count() as u64;
        assert_eq!(counts.get(&format!("/{name}/sea/state")), Some(&states), "{counts:?}");
        assert!(counts.contains_key(&format!("/{name}/sea/command")), "{counts:?}");
    }
    assert!(counts.contains_key("/sea/status") && !counts.contains_key("/hip/sea/status"), "{counts:?}");
}

/// The heartbeats and states of one axis's record.
fn safety_of(rec: &Path, name: &str) -> (Vec<sea_core::msg::SafetyMsg>, Vec<sea_core::msg::StateMsg>) {
    let record = sea::record::read(&rec.join(format!("{name}.rec"))).unwrap();
    assert!(record.complete, "{name}: {}", record.condition());
    let mut beats = Vec::new();
    let mut states = Vec::new();
    for f in &record.frames {
        match f {
            sea::record::Frame::Safety(h) => beats.push(*h),
            sea::record::Frame::State(s) => states.push(*s),
            _ => {}
        }
    }
    (beats, states)
}

#[test]
fn a_limit_trip_on_one_axis_stops_that_axis_or_every_axis_as_trip_scope_says() {
    let _one_at_a_time = serial();
    // The knee's torque limit is below what the 7 + 3 sin mN m reference needs.
    let robot = ROBOT.replace(
        "[axis.controller]\nkind = \"pid\"",
        "[axis.controller]\nkind = \"pid\"\n[axis.supervisor]\ntorque_max_nm = 0.004",
    );
    for scope in ["axis", "all"] {
        let dir = tempfile::tempdir().unwrap();
        let text = format!("[supervisor]\ntrip_scope = \"{scope}\"\n{robot}");
        let rec = robot_run(dir.path(), &text, "1", &prefix(&format!("scope{scope}")));
        let (knee, knee_states) = safety_of(&rec, "knee");
        let trip = knee.iter().find(|h| h.enable == 0 && h.trip_code != 0).expect("the knee trips");
        assert_eq!(trip.trip_code, 2, "a torque trip: {}", trip.text.as_string());
        assert!(trip.text.as_string().starts_with("knee: torque command"), "{}", trip.text.as_string());
        let last = knee_states.last().unwrap();
        assert!(last.flags & sea_core::msg::STATE_FLAG_SAFE != 0, "the knee ends in its safe state");
        let csvs = export_csvs(dir.path(), &rec);
        for name in ["hip", "ankle", "wrist"] {
            let (beats, states) = safety_of(&rec, name);
            let off = beats.iter().find(|h| h.enable == 0 && h.trip_code != 0);
            match scope {
                "axis" => {
                    assert!(off.is_none(), "{name} was disabled with trip_scope axis: {off:?}");
                    // Untouched by the knee: the very trace of the axis alone.
                    let csv = csvs.join(format!("{name}.csv"));
                    let config = dir.path().join(format!("{name}.toml"));
                    std::fs::write(&config, alone(name)).unwrap();
                    let out = dir.path().join(name);
                    let cfg = config.to_str().unwrap();
                    sea(&["sim", "--duration", "1", "--config", cfg, "--out", out.to_str().unwrap()]);
                    let (a, b) = (std::fs::read(&csv).unwrap(), std::fs::read(out.join("trace.csv")).unwrap());
                    assert!(a == b, "{name} with trip_scope axis: its trace differs from the axis alone");
                }
                _ => {
                    let off = off.unwrap_or_else(|| panic!("{name} stays enabled with trip_scope all"));
                    assert_eq!(off.trip_code, 13, "{}", off.text.as_string());
                    assert_eq!(off.text.as_string(), format!("{name}: axis `knee` tripped (trip_scope all)"));
                    assert_eq!(off.seq, trip.seq, "{name} stops in the knee's cycle");
                    let safe = states.last().unwrap().flags & sea_core::msg::STATE_FLAG_SAFE != 0;
                    assert!(safe, "{name} ends in its safe state");
                }
            }
        }
        // In process the robot trips the same way: `sea sim` of the robot gives
        // every axis the stack's trace, byte for byte.
        let sim = dir.path().join("sim");
        let robot_toml = dir.path().join("robot.toml");
        sea(&["sim", "--duration", "1", "--config", robot_toml.to_str().unwrap(), "--out", sim.to_str().unwrap()]);
        for name in AXES {
            let csv = csvs.join(format!("{name}.csv"));
            let (a, b) = (std::fs::read(&csv).unwrap(), std::fs::read(sim.join(name).join("trace.csv")).unwrap());
            assert!(a == b, "{name} with trip_scope {scope}: sea sim of the robot differs from the stack");
        }
    }
}

/// The pid of role `role` of stack `prefix` (`sea node ROLE --prefix P`), waiting up to 10 s.
fn pid_of(role: &str, prefix: &str) -> Option<u32> {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let want = ["node", role, "--prefix", prefix];
    while std::time::Instant::now() < until {
        for e in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else { continue };
            let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
            if args.windows(4).any(|w| w.iter().zip(want).all(|(a, b)| *a == b.as_bytes())) {
                return e.file_name().to_string_lossy().parse().ok();
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    None
}

#[test]
fn killing_a_process_of_a_robot_puts_every_axis_in_the_safe_state() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("robotkill");
    let file = dir.path().join("robot.toml");
    std::fs::write(&file, ROBOT).unwrap();
    let rec = dir.path().join("rec");
    let up = Command::new(sea_exe())
        .args(["up", "--headless", "--duration", "60", "--prefix", &p, "--config", file.to_str().unwrap()])
        .args(["--record", rec.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let controller = pid_of("controller", &p).expect("the controller runs");
    // Torque on every axis, tracking for a while (an explained trip of the
    // host's on the way is reset, as an operator would).
    let mut op = watch(&p, "robotkill", std::time::Instant::now());
    keep_armed(&mut op, std::time::Duration::from_secs(60)).expect("armed");
    std::thread::sleep(std::time::Duration::from_millis(300));
    keep_armed(&mut op, std::time::Duration::from_secs(60)).expect("armed");
    let kill_seq = op.state(std::time::Duration::from_secs(1)).unwrap().expect("a state").seq;
    // SAFETY: kill takes a pid and a signal number only.
    #[allow(unsafe_code)]
    let killed = unsafe { libc::kill(controller as i32, libc::SIGKILL) };
    assert_eq!(killed, 0);
    // Every axis trips within the controller's budget (20 ms); then Ctrl-C.
    std::thread::sleep(std::time::Duration::from_millis(500));
    // SAFETY: as above; `up` is this test's child, not yet reaped.
    #[allow(unsafe_code)]
    let interrupted = unsafe { libc::kill(up.id() as i32, libc::SIGINT) };
    assert_eq!(interrupted, 0);
    let out = up.wait_with_output().unwrap();
    assert!(!out.status.success(), "sea up says a process died");
    let mut tripped_at = Vec::new();
    for name in AXES {
        let (beats, states) = safety_of(&rec, name);
        let trip = beats
            .iter()
            .find(|h| h.enable == 0 && h.trip_code != 0 && h.trip_seq >= kill_seq)
            .unwrap_or_else(|| panic!("{name} never tripped"));
        let text = trip.text.as_string();
        let all = trips(&beats, 5e-4);
        let latched = all.iter().find(|t| t.seq == trip.trip_seq).expect("the trip");
        if text.starts_with(&format!("{name}: controller silent")) {
            assert_eq!(trip.trip_code, 7, "{name}: {text}");
        } else {
            // The host stalled a role beyond its budget just before the kill: its
            // trip came first, and it is explained.
            assert!(latched.explained, "{name}: the first trip after the kill: {latched:?}");
            eprintln!("{name}: a trip of the host's came before the controller's: {}", latched.text);
        }
        let last = states.last().unwrap();
        assert!(last.flags & sea_core::msg::STATE_FLAG_SAFE != 0, "{name} ends in its safe state");
        tripped_at.push(trip.seq);
    }
    let first = tripped_at[0];
    assert!(tripped_at.iter().all(|s| *s == first), "every axis trips in the same cycle: {tripped_at:?}");
    no_files_left(&p);
}

/// `supervisor.arm = "on_reset"`: the stack waits for `sea reset` with
/// torque off (the `--no-tui` status line says ARMING and why), then arms.
#[test]
fn arm_on_reset_waits_for_sea_reset_and_the_status_line_says_arming() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("onreset");
    let rec = dir.path().join("run.rec");
    let up = Command::new(sea_exe())
        .args(["up", "--no-tui", "--skip-doctor", "--duration", "4", "--prefix", &p])
        .args(["--record", rec.to_str().unwrap(), "--set", "supervisor.arm=\"on_reset\""])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The status line comes once a second; the reset after two of them.
    std::thread::sleep(std::time::Duration::from_millis(2200));
    let reset = sea(&["reset", "--prefix", &p]);
    let said = String::from_utf8_lossy(&reset.stdout);
    assert!(said.contains("reset: arming") && said.contains("armed at cycle"), "{said}");
    let out = up.wait_with_output().unwrap();
    assert!(out.status.success(), "sea up");
    let lines = String::from_utf8_lossy(&out.stdout);
    assert!(lines.contains("ARMING: arming: waiting for `sea reset`"), "{lines}");
    // (That it armed is in the record below: on a host that stalls, it may
    // arm and trip again between two status lines.)
    // Torque only after the reset: no enabling heartbeat before it, and no trip at all.
    let record = sea::record::read(&rec).unwrap();
    let beats = heartbeats(&record);
    let reset_at = beats.iter().find(|h| h.operator_request_id != 0).expect("the reset answered").seq;
    let armed = beats.iter().find(|h| h.enable == 1).expect("armed").seq;
    assert!(armed >= reset_at + 299, "armed at {armed}, the reset at {reset_at}: 300 clean cycles after it");
    let before: Vec<_> = beats.iter().filter(|h| h.seq < reset_at && h.silent_cycles == 0).collect();
    let waited = !before.is_empty() && before.iter().all(|h| h.flags & sea_core::msg::SAFETY_FLAG_ARMING != 0);
    assert!(waited, "torque off and arming for each of the {} cycles before the reset", before.len());
    // No trip but the host's (a stall beyond its budget), explained.
    let unexplained: Vec<_> = trips(&beats, 5e-4).into_iter().filter(|t| !t.explained).collect();
    assert!(unexplained.is_empty(), "unexplained trips: {unexplained:?}");
    no_files_left(&p);
}
