//! The EtherCAT backend end to end, as root: a veth pair between two
//! network namespaces (created and removed by the test), the software
//! device (`sea ethercat-device`) in one, the whole stack (`sea up
//! --backend ethercat`) in the other. Shows: force tracking on sine-1hz
//! within tolerance of the sim backend (lockstep runs of both), the two runs' configs differing only
//! in drive-io's keys, the safe state when the device process is killed
//! or the link is cut, a drive fault and its reset, SOEM bringing the device
//! up, and `sea identify` finding the device's plant over the bus. They are
//! `#[ignore]`d (root needed) and `.ci/run` runs them; without root they fail.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use sea::record::{read, Frame, Record};
use sea::stack::armed::keep_armed;
use sea_core::msg::{
    SafetyMsg, StateMsg, SAFETY_FLAG_EXPLAINED, STATE_FLAG_BUS_FAULT, STATE_FLAG_DRIVE_FAULT, STATE_FLAG_SAFE,
};
use sea_core::Config;

use crate::support::{self, sea_exe, serial, watch, WITHIN};

/// Both ends of a veth pair, each in its own namespace; removed on drop.
struct Link {
    master_ns: String,
    device_ns: String,
    master_if: String,
    device_if: String,
}

fn ip(args: &[&str]) -> bool {
    Command::new("ip").args(args).stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success())
}

/// Why these tests are ignored by `cargo test --workspace` (`.ci/run` runs them with `--ignored`).
const NEEDS_ROOT: &str = "needs root, iproute2 and network namespaces (veth); .ci/run runs it";

/// Root, iproute2 and network namespaces are there: a test run without them fails, saying so.
/// (Probed once per test binary: the tests run in parallel threads of one process.)
fn require_privileges() {
    static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *OK.get_or_init(|| {
        let root = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.starts_with(b"0\n"));
        let probe = format!("seaprobe{}", std::process::id());
        root && ip(&["netns", "add", &probe]) && ip(&["netns", "del", &probe])
    });
    assert!(ok, "{NEEDS_ROOT}");
}

impl Link {
    /// The pair, named after this test process and `tag`.
    fn create(tag: &str) -> Self {
        let id = std::process::id() % 100_000;
        let link = Self {
            master_ns: format!("seam{id}{tag}"),
            device_ns: format!("sead{id}{tag}"),
            master_if: format!("ecm{id}{tag}"),
            device_if: format!("ecd{id}{tag}"),
        };
        let ok = ip(&["netns", "add", &link.master_ns])
            && ip(&["netns", "add", &link.device_ns])
            && ip(&["link", "add", &link.master_if, "type", "veth", "peer", "name", &link.device_if])
            && ip(&["link", "set", &link.master_if, "netns", &link.master_ns])
            && ip(&["link", "set", &link.device_if, "netns", &link.device_ns])
            && ip(&["netns", "exec", &link.master_ns, "ip", "link", "set", &link.master_if, "up"])
            && ip(&["netns", "exec", &link.device_ns, "ip", "link", "set", &link.device_if, "up"]);
        assert!(ok, "creating the namespaces and the veth pair failed");
        link
    }

    /// The software device in its namespace (above the stack's priorities,
    /// as a drive has its own CPU), once it listens.
    fn device(&self) -> Child {
        self.device_with(&[])
    }

    /// [`Link::device`] with extra flags (fault injection).
    fn device_with(&self, extra: &[&str]) -> Child {
        let mut child = Command::new("ip")
            .args(["netns", "exec", &self.device_ns])
            .arg(sea_exe())
            .args(["ethercat-device", "--interface", &self.device_if, "--rt-priority", "85"])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the device");
        let stderr = child.stderr.take().expect("piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if line.contains("listening") {
                    let _ = tx.send(());
                }
            }
        });
        if rx.recv_timeout(Duration::from_secs(20)).is_err() {
            stop(child);
            panic!("the device did not start listening within 20 s");
        }
        child
    }

    /// `sea up` in the master namespace.
    fn up(&self, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.master_ns]).arg(sea_exe()).arg("up").args(args);
        c
    }

    /// `sea reset` on the stack `prefix`, from the master namespace.
    fn reset(&self, prefix: &str) -> Output {
        Command::new("ip")
            .args(["netns", "exec", &self.master_ns])
            .arg(sea_exe())
            .args(["reset", "--prefix", prefix])
            .output()
            .expect("sea reset")
    }

    /// `sea reset` on the stack `prefix` until it is accepted (at most
    /// [`WITHIN`]): a reset is refused while a condition still holds, and on
    /// a loaded host that can be a stall of the moment, as an operator sees.
    fn reset_accepted(&self, prefix: &str) -> Output {
        let t0 = Instant::now();
        loop {
            let out = self.reset(prefix);
            let refused = String::from_utf8_lossy(&out.stderr).contains("refused");
            if out.status.success() || !refused || t0.elapsed() > WITHIN {
                return out;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn cut(&self) {
        assert!(ip(&["netns", "exec", &self.master_ns, "ip", "link", "set", &self.master_if, "down"]));
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        // Deleting a namespace destroys the veth end in it, and with it the pair.
        ip(&["netns", "del", &self.master_ns]);
        ip(&["netns", "del", &self.device_ns]);
    }
}

fn stop(mut child: Child) {
    let _ = child.kill();
    let _ = child.wait();
}

fn check(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn up_args<'a>(p: &'a str, rec: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    // No preflight: these runs are about the bus, not the host.
    let mut a = vec![
        "--headless",
        "--skip-doctor",
        "--prefix",
        p,
        "--record",
        rec.to_str().unwrap(),
        "--set",
        "scenario.name=\"sine-1hz\"",
    ];
    a.extend_from_slice(extra);
    a
}

fn states(rec: &Path) -> (Config, Vec<StateMsg>) {
    let r = read(rec).expect("record");
    let config = Config::load(Some(&r.header.config_toml), &[]).expect("recorded config");
    (config, state_msgs(&r))
}

fn state_msgs(r: &Record) -> Vec<StateMsg> {
    r.frames.iter().filter_map(|f| if let Frame::State(s) = f { Some(*s) } else { None }).collect()
}

/// `sea up --backend ethercat` on `link` for `duration` s, in the background
/// (stdout discarded, stderr into `rec` with `.log` appended, for the failure messages).
fn spawn_up(link: &Link, prefix: &str, rec: &Path, duration: &str) -> Child {
    let log = std::fs::File::create(rec.with_extension("log")).expect("sea up log");
    link.up(&up_args(prefix, rec, &["--duration", duration, "--backend", "ethercat", "--interface", &link.master_if]))
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("start sea up")
}

/// What `sea up` (started by [`spawn_up`] with `rec`) wrote to stderr.
fn up_log(rec: &Path) -> String {
    std::fs::read_to_string(rec.with_extension("log")).unwrap_or_default()
}

/// Wait (at most 60 s) until the stack `prefix` has run `cycles` cycles: a
/// fault comes after so much tracking however long the bring-up took on a
/// loaded host (shared memory is not per network namespace, so the test
/// watches the stack from here).
fn wait_for_cycle(prefix: &str, cycles: u64) {
    let (t0, within) = (Instant::now(), WITHIN);
    let op = watch(prefix, "netnswatch", t0);
    while op.state(Duration::from_millis(50)).expect("state").is_none_or(|s| s.seq < cycles) {
        assert!(t0.elapsed() < within, "the stack {prefix} did not reach cycle {cycles} within {within:?}");
    }
}

/// Wait (at most 60 s) until the supervisor of `prefix` has latched a trip
/// of `code`; `other` is called once for each other trip that latches
/// meanwhile (a host stall beyond its budget, for instance), with its
/// heartbeat half a second after it latched: a silent role reports how late
/// it woke only once it is back, and the trip's text and flags settle then.
fn wait_for_trip_or(prefix: &str, code: u32, mut other: impl FnMut(&SafetyMsg)) {
    const SETTLE: Duration = Duration::from_millis(500);
    let (t0, within) = (Instant::now(), WITHIN);
    let op = watch(prefix, "netnstrip", t0);
    let mut last: Option<SafetyMsg> = None;
    // The other trip latched now, when it was first seen, and whether `other` had it.
    let mut latched: Option<(u64, Instant, bool)> = None;
    loop {
        let h = op.safety(Duration::from_millis(50)).expect("safety");
        if let Some(h) = h {
            if h.trip_code == code {
                return;
            }
            if h.trip_code != 0 {
                match &mut latched {
                    Some((seq, since, done)) if *seq == h.trip_seq => {
                        if !*done && since.elapsed() >= SETTLE {
                            *done = true;
                            other(&h);
                        }
                    }
                    _ => latched = Some((h.trip_seq, Instant::now(), false)),
                }
            }
        }
        last = h.or(last);
        let seen = last.map(|h| (h.trip_code, h.text.as_string()));
        assert!(t0.elapsed() < within, "no trip {code} on {prefix} within {within:?}; the last heartbeat: {seen:?}");
    }
}

/// Wait (at most 60 s) until the stack `prefix` applies torque again, out
/// of its safe state: however long the arming takes on a throttled host.
fn wait_for_torque(prefix: &str) {
    let (t0, within) = (Instant::now(), WITHIN);
    let op = watch(prefix, "netnstorque", t0);
    let mut applied = 0;
    while applied < 200 {
        let s = op.state(Duration::from_millis(50)).expect("state");
        if s.is_some_and(|s| s.flags & STATE_FLAG_SAFE == 0 && s.u_applied_nm != 0.0) {
            applied += 1;
        }
        assert!(t0.elapsed() < within, "no torque on {prefix} within {within:?} of the reset");
    }
}

/// Stop `child` (a `sea up`) as the terminal's Ctrl-C would.
fn interrupt(child: &Child) {
    // SAFETY: kill() only sends a signal, to a child this test started and has not reaped.
    #[allow(unsafe_code)]
    let sent = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(sent, 0, "SIGINT to sea up");
}

/// Wait for `child` to exit (at most 30 s, then it is killed and the test fails).
fn wait_bounded(mut child: Child) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("wait") {
            return s;
        }
        if t0.elapsed() > Duration::from_secs(30) {
            stop(child);
            panic!("sea up did not finish within 30 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// RMS of F_des - F_meas after the first second (the measured spring torque:
/// the EtherCAT backend has no simulated truth), N m.
/// Which cycles (by their time, s) no bus fault touched, and how many bus
/// faults there were: a failed exchange (the device process stalled by the
/// host beyond the frame's timeout) and the 50 ms after it are left out of
/// a comparison of the backends, on the same cycles of both.
fn untouched_by_bus_faults(states: &[StateMsg], period_s: f64) -> (impl Fn(f64) -> bool, usize) {
    let faults: Vec<f64> =
        states.iter().filter(|s| s.flags & STATE_FLAG_BUS_FAULT != 0).map(|s| s.seq as f64 * period_s).collect();
    let n = faults.len();
    (move |t: f64| !faults.iter().any(|f| t >= *f - period_s / 2.0 && t < f + 0.05), n)
}

/// The RMS force error of record `rec` from 1 s on, over the cycles
/// `judged` keeps (by their time, s), exported through `csv`.
fn rms_error(rec: &Path, csv: &Path, judged: &dyn Fn(f64) -> bool) -> f64 {
    let out = Command::new(sea_exe())
        .args(["export", rec.to_str().unwrap(), "--csv", csv.to_str().unwrap()])
        .output()
        .expect("sea export");
    check(&out, "sea export");
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t, fd, fm) = (col("t_s"), col("f_des_nm"), col("f_meas_nm"));
    let (mut n, mut sum) = (0, 0.0);
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|f| f.parse().unwrap_or(f64::NAN)).collect();
        if v[t] >= 1.0 && judged(v[t]) {
            sum += (v[fd] - v[fm]).powi(2);
            n += 1;
        }
    }
    (sum / f64::from(n.max(1))).sqrt()
}

/// The config keys (flattened TOML paths) whose values differ.
fn differing_keys(a: &Config, b: &Config) -> Vec<String> {
    fn flat(prefix: &str, v: &toml::Value, out: &mut Vec<(String, String)>) {
        match v {
            toml::Value::Table(t) => t.iter().for_each(|(k, v)| flat(&format!("{prefix}{k}."), v, out)),
            other => out.push((prefix.trim_end_matches('.').to_string(), other.to_string())),
        }
    }
    let (mut fa, mut fb) = (Vec::new(), Vec::new());
    flat("", &toml::Value::try_from(a).unwrap(), &mut fa);
    flat("", &toml::Value::try_from(b).unwrap(), &mut fb);
    fa.iter().filter(|x| !fb.contains(x)).map(|(k, _)| k.clone()).collect()
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn the_ethercat_stack_tracks_like_the_sim_backend_and_only_drive_io_config_differs() {
    require_privileges();
    let _one = serial();
    let link = Link::create("t");
    let dir = tempfile::tempdir().unwrap();
    let device = link.device();
    let p = format!("e{}t", std::process::id());
    let (ec_rec, sim_rec) = (dir.path().join("ec.rec"), dir.path().join("sim.rec"));
    let iface = link.master_if.clone();
    // Lockstep: the comparison of the backends without this VM's scheduling
    // stalls (realtime runs on EtherCAT are in the kill and cut tests below;
    // their tracking under stalls is measured in the README). The exchange of
    // every cycle still crosses the veth pair to the device process.
    let ec_args = ["--clock", "lockstep", "--duration", "4", "--backend", "ethercat", "--interface", &iface];
    let ec = link.up(&up_args(&p, &ec_rec, &ec_args)).output().unwrap();
    stop(device);
    check(&ec, "sea up --backend ethercat");
    let sim = link.up(&up_args(&p, &sim_rec, &["--clock", "lockstep", "--duration", "4"])).output().unwrap();
    check(&sim, "sea up (sim)");

    let (ec_config, ec_states) = states(&ec_rec);
    let (sim_config, _) = states(&sim_rec);
    let mut keys = differing_keys(&ec_config, &sim_config);
    keys.sort();
    assert_eq!(keys, ["drive.backend", "drive.ethercat.interface"], "only drive-io's keys differ");
    let normal = ec_states.iter().filter(|s| s.flags & (STATE_FLAG_BUS_FAULT | STATE_FLAG_SAFE) == 0).count();
    assert!(normal as f64 > 0.95 * ec_states.len() as f64, "{normal} of {} cycles normal", ec_states.len());
    let (judged, faults) = untouched_by_bus_faults(&ec_states, ec_config.timing.sample_period_s);
    let ec_rms = rms_error(&ec_rec, &dir.path().join("ec.csv"), &judged);
    let sim_rms = rms_error(&sim_rec, &dir.path().join("sim.csv"), &judged);
    eprintln!(
        "sine-1hz RMS force error: ethercat {ec_rms:.3e} N m, sim {sim_rms:.3e} N m ({:.2}x), {} bus faults left out",
        ec_rms / sim_rms,
        faults
    );
    // One more period of delay (the command acts from the next exchange) and
    // the torque resolution of 1 per mille of the rated torque (3e-5 N m):
    // measured 1.08x.
    assert!(ec_rms <= 1.3 * sim_rms, "ethercat {ec_rms:.3e} vs sim {sim_rms:.3e} N m");
}

/// Run 5 s on EtherCAT, `fault` after 3000 cycles (1.5 s of tracking,
/// however long the bring-up took; the check wants 1 s before the fault);
/// the states from then on.
fn run_and_break(tag: &str, fault: impl FnOnce(&Link, Child) -> Option<Child>) -> (Config, Vec<StateMsg>, String) {
    let _one = serial();
    let link = Link::create(tag);
    let dir = tempfile::tempdir().unwrap();
    let device = link.device();
    let p = format!("e{}{tag}", std::process::id());
    let rec = dir.path().join("run.rec");
    let up = spawn_up(&link, &p, &rec, "5");
    wait_for_cycle(&p, 3000);
    let device = fault(&link, device);
    let status = wait_bounded(up);
    if let Some(d) = device {
        stop(d);
    }
    let log = up_log(&rec);
    assert!(status.success(), "sea up exits cleanly after the fault (drive-io stays in the safe state): {log}");
    let (config, states) = states(&rec);
    (config, states, log)
}

fn assert_safe_after_the_break(config: &Config, states: &[StateMsg], log: &str) {
    // The break: where the last run of lost exchanges begins (a single late
    // reply on this VM also counts as lost, and recovers at once).
    let lost = |s: &StateMsg| s.flags & STATE_FLAG_BUS_FAULT != 0;
    let first = states.iter().rposition(|s| !lost(s)).map_or(0, |i| i + 1);
    let ok_before = states[..first].iter().filter(|s| !lost(s)).count();
    assert!(
        ok_before > 2000,
        "tracked before the break ({ok_before} good exchanges of {} states, break at cycle {first}); sea up said: {log}",
        states.len()
    );
    let within = config.drive.command_budget_cycles as usize + 1;
    let safe_from = states[first..].iter().position(|s| s.flags & STATE_FLAG_SAFE != 0).expect("safe state");
    assert!(safe_from <= within, "safe state {safe_from} cycles after the first lost exchange (bound {within})");
    let after = &states[first + within..];
    assert!(after.len() > 1000, "the run went on after the break ({} cycles)", after.len());
    assert!(after.iter().all(|s| s.flags & STATE_FLAG_SAFE != 0), "drive-io stays in the safe state without the drive");
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn killing_the_device_puts_drive_io_in_the_safe_state() {
    require_privileges();
    let (config, states, log) = run_and_break("k", |_, mut device| {
        device.kill().unwrap();
        device.wait().unwrap();
        None
    });
    assert_safe_after_the_break(&config, &states, &log);
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn cutting_the_link_puts_drive_io_in_the_safe_state() {
    require_privileges();
    let (config, states, log) = run_and_break("c", |link, device| {
        link.cut();
        Some(device)
    });
    assert_safe_after_the_break(&config, &states, &log);
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn a_drive_fault_trips_with_its_code_and_one_reset_brings_torque_back() {
    require_privileges();
    let _one = serial();
    let link = Link::create("f");
    let dir = tempfile::tempdir().unwrap();
    // The fault once the stack is armed and tracking (SIGUSR1 to the device);
    // its cause is gone 50 ms later, the drive stays in Fault until a reset.
    // The stack runs until the test has seen torque come back, however long
    // the bring-up took under load.
    let device =
        link.device_with(&["--drive-fault-on-signal", "--drive-fault-for", "100", "--drive-fault-code", "0x2310"]);
    let p = format!("e{}f", std::process::id());
    let rec = dir.path().join("run.rec");
    let up = spawn_up(&link, &p, &rec, "60");
    // Torque on first (an explained trip of the host's on the way is reset,
    // and the stack tracks half a second after): a trip latched before the
    // fault would hide it (the first trip is the one latched).
    let mut op = watch(&p, "netnsarm", Instant::now());
    keep_armed(&mut op, WITHIN).expect("armed");
    std::thread::sleep(Duration::from_millis(500));
    keep_armed(&mut op, WITHIN).expect("armed");
    // SAFETY: kill() only sends a signal, to a child this test started and has not reaped.
    #[allow(unsafe_code)]
    let cued = unsafe { libc::kill(device.id() as libc::pid_t, libc::SIGUSR1) };
    assert_eq!(cued, 0, "SIGUSR1 to the device");
    // A host stall beyond its budget may trip first (explained); reset it, as
    // an operator would, and the drive fault trips when it comes.
    wait_for_trip_or(&p, 12, |h| {
        assert!(h.flags & SAFETY_FLAG_EXPLAINED != 0, "an unexplained trip: {}", h.text.as_string());
        check(&link.reset_accepted(&p), "sea reset of a host stall");
    });
    // The reset 0.8 s after the fault tripped: its cause went away 100
    // exchanges (50 ms) after it, so the drive stays in Fault only for lack of
    // a reset. The stack runs on until torque is back, then stops.
    std::thread::sleep(Duration::from_millis(800));
    let reset = link.reset_accepted(&p);
    wait_for_torque(&p);
    interrupt(&up);
    let status = wait_bounded(up);
    stop(device);
    assert!(status.success());
    check(&reset, "sea reset");
    let r = read(&rec).expect("record");
    let states = state_msgs(&r);
    let trip = r.frames.iter().find_map(|f| match f {
        Frame::Safety(h) if h.trip_code == 12 => Some(*h),
        _ => None,
    });
    let trip = trip.expect("the supervisor tripped on the drive fault");
    assert!(trip.text.as_string().contains("0x2310"), "{}", trip.text.as_string());
    let first = states.iter().position(|s| s.flags & STATE_FLAG_DRIVE_FAULT != 0).expect("drive fault published");
    assert_eq!(states[first].drive_error, 0x2310);
    let cleared =
        states[first..].iter().position(|s| s.flags & STATE_FLAG_DRIVE_FAULT == 0).expect("the fault cleared") + first;
    // Not cleared by itself: the cause went away after 100 exchanges, the reset came 0.8 s after the trip.
    assert!(cleared - first > 1000, "the drive stayed in Fault until the reset ({} cycles)", cleared - first);
    assert!(states[cleared..].iter().any(|s| s.u_applied_nm != 0.0), "torque back after the one reset");
}

/// A Python with pysoem (SOEM, the most used open-source EtherCAT master,
/// compiled into pysoem's wheel), in a venv this test makes once.
fn soem_python() -> std::path::PathBuf {
    support::python_with("soem-venv", &["pysoem"], "pysoem")
}

/// A second, independent master: SOEM (through pysoem) brings the software
/// device up as it would any CoE drive: config_init (one device, its SII
/// identity), SDOs (0x1000, 0x6060, 0x1C00, the PDO assignment and mapping,
/// an abort for a missing object), config_dc, config_map, SAFE-OP, SYNC0, OP,
/// 500 cycles of process data, CiA 402 to Operation enabled and a target
/// torque reported back, back to INIT (`tests/soem/bringup.py`). Every cycle
/// that comes back has the working counter SOEM expects (outputs x 2 + inputs
/// = 3) and correct inputs; a cycle lost to a host stall is counted, not a failure
/// (unless there are more than a few).
#[test]
#[ignore = "needs root, network namespaces (veth) and PyPI for pysoem (SOEM); .ci/run runs it"]
fn soem_brings_the_software_device_up_to_op_with_process_data() {
    require_privileges();
    let _one_at_a_time = serial();
    let python = soem_python();
    let link = Link::create("so");
    let device = link.device();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/soem/bringup.py");
    let out = Command::new("ip")
        .args(["netns", "exec", &link.master_ns])
        .arg(&python)
        .arg(script)
        .arg(&link.master_if)
        .output()
        .expect("run the SOEM bring-up");
    stop(device);
    check(&out, "the SOEM bring-up");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().rev().find(|l| l.starts_with('{')).expect("a JSON summary line");
    let summary: serde_json::Value = serde_json::from_str(line).expect("JSON");
    assert_eq!(summary["passed"], true, "{line}");
    assert_eq!(summary["found"], 1, "{line}");
    assert_eq!(summary["identity"]["name"], "sea software CiA 402 drive", "{line}");
    assert_eq!(summary["expected_wkc"], 3, "{line}");
    // A cycle may be lost to a stall of this host longer than the script's
    // receive timeout (100 ms); every cycle that came back had the expected
    // working counter and correct process data (the script checks both, and
    // allows at most a few lost cycles).
    let lost = summary["lost_cycles"].as_array().expect("lost_cycles").len() as u64;
    eprintln!("SOEM: {} of 500 cycles answered, {lost} lost: {}", summary["answered"], summary["lost_cycles"]);
    assert_eq!(summary["answered"].as_u64().expect("answered") + lost, 500, "{line}");
    let counts = summary["wkc_counts"].as_object().expect("wkc_counts");
    assert!(counts.keys().all(|w| w == "3" || w == "-1"), "only the expected working counter or no frame: {line}");
    assert_eq!(summary["checks"]["process_data"], true, "{line}");
    assert_eq!(summary["sdo"]["0x1C00"], serde_json::json!([1, 2, 3, 4]), "sync manager communication types");
    assert_eq!(summary["cia402"], "operation enabled", "{line}");
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn identify_over_ethercat_finds_the_software_drives_plant() {
    require_privileges();
    let _one = serial();
    let link = Link::create("i");
    let dir = tempfile::tempdir().unwrap();
    // The drive's plant (the device builds it from its own config): the tuning issue's perturbation, link free.
    let plant = [
        "plant.environment.kind=\"free\"",
        "plant.model.m2_kgm2=5.6e-6",
        "plant.model.k_nm_per_rad=0.119",
        "plant.model.b1_nms_per_rad=2.36e-4",
        "plant.model.b2_nms_per_rad=1.97e-4",
    ];
    let mut device_args = Vec::new();
    for s in &plant {
        device_args.extend_from_slice(&["--set", s]);
    }
    let device = link.device_with(&device_args);
    let out = dir.path().join("identify");
    let iface = link.master_if.clone();
    let o = Command::new("ip")
        .args(["netns", "exec", &link.master_ns])
        .arg(sea_exe())
        .args(["identify", "--backend", "ethercat", "--interface", &iface, "--link", "free", "--clock", "lockstep"])
        .args(["--no-rt", "--periods", "6", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    stop(device);
    check(&o, "sea identify --backend ethercat");
    let toml = std::fs::read_to_string(out.join("identified.toml")).unwrap();
    let n = Config::load(Some(&toml), &[]).unwrap().nominal;
    let truth = [(n.m1_kgm2, 2.2e-6, "m1"), (n.m2_kgm2, 5.6e-6, "m2"), (n.k_nm_per_rad, 0.119, "k")];
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    for (got, want, name) in truth {
        assert!((got / want - 1.0).abs() <= 0.03, "{name}: {got} vs {want}");
    }
    for (got, want, name) in [(n.b1_nms_per_rad, 2.36e-4, "b1"), (n.b2_nms_per_rad, 1.97e-4, "b2")] {
        assert!((got / want - 1.0).abs() <= 0.20, "{name}: {got} vs {want}");
    }
}

/// Four axes with different links and gains, for the chain tests: the
/// device serves one SubDevice per axis (its plant from the axis's config),
/// the stack drives them as one segment.
const CHAIN_ROBOT: &str = r#"
[[axis]]
name = "hip"

[[axis]]
name = "knee"
[axis.plant.model]
m2_kgm2 = 6.0e-6

[[axis]]
name = "ankle"
[axis.controller]
poles_rad_s = [-120.0, -120.0, -125.0, -125.0]

[[axis]]
name = "wrist"
[axis.plant.model]
m2_kgm2 = 3.0e-6
"#;
const CHAIN_AXES: [&str; 4] = ["hip", "knee", "ankle", "wrist"];

/// Lockstep on a chain of the robot's drives and on the sim backend: every
/// axis tracks within 1.3x of its sim run.
fn chain_tracks_like_sim(tag: &str, robot_toml: &str, names: &[String]) {
    require_privileges();
    let _one = serial();
    let link = Link::create(tag);
    let dir = tempfile::tempdir().unwrap();
    let robot = dir.path().join("robot.toml");
    std::fs::write(&robot, robot_toml).unwrap();
    let cfg = robot.to_str().unwrap();
    let device = link.device_with(&["--config", cfg]);
    let p = format!("e{}{tag}", std::process::id());
    let (ec_rec, sim_rec) = (dir.path().join("ec"), dir.path().join("sim"));
    let iface = link.master_if.clone();
    let ec_args = ["--clock", "lockstep", "--duration", "4", "--backend", "ethercat", "--interface", &iface];
    let ec = link.up(&up_args(&p, &ec_rec, &[&ec_args[..], &["--config", cfg]].concat())).output().unwrap();
    stop(device);
    check(&ec, "sea up --backend ethercat on a chain");
    let sim_args = ["--clock", "lockstep", "--duration", "4", "--config", cfg];
    let sim = link.up(&up_args(&p, &sim_rec, &sim_args)).output().unwrap();
    check(&sim, "sea up (sim) of the robot");
    for name in names {
        let (ec_file, sim_file) = (ec_rec.join(format!("{name}.rec")), sim_rec.join(format!("{name}.rec")));
        let (ec_config, ec_states) = states(&ec_file);
        let normal = ec_states.iter().filter(|s| s.flags & (STATE_FLAG_BUS_FAULT | STATE_FLAG_SAFE) == 0).count();
        assert!(normal as f64 > 0.95 * ec_states.len() as f64, "{name}: {normal} of {} cycles normal", ec_states.len());
        let (judged, faults) = untouched_by_bus_faults(&ec_states, ec_config.timing.sample_period_s);
        let ec_rms = rms_error(&ec_file, &dir.path().join(format!("ec-{name}.csv")), &judged);
        let sim_rms = rms_error(&sim_file, &dir.path().join(format!("sim-{name}.csv")), &judged);
        let ratio = ec_rms / sim_rms;
        eprintln!("{name}: sine-1hz RMS ethercat {ec_rms:.3e} N m, sim {sim_rms:.3e} N m ({ratio:.2}x), {faults} bus faults left out");
        assert!(ec_rms <= 1.3 * sim_rms, "{name}: ethercat {ec_rms:.3e} vs sim {sim_rms:.3e} N m");
    }
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn a_chain_of_four_drives_tracks_like_the_sim_backend_on_every_axis() {
    let names: Vec<String> = CHAIN_AXES.iter().map(|n| n.to_string()).collect();
    chain_tracks_like_sim("ch", CHAIN_ROBOT, &names);
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn a_chain_of_twelve_drives_tracks_like_the_sim_backend_on_every_axis() {
    // Every third axis with a heavier link.
    let names: Vec<String> = (0..12).map(|i| format!("j{i}")).collect();
    let robot: String = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let own = if i % 3 == 1 { "[axis.plant.model]\nm2_kgm2 = 6.0e-6\n" } else { "" };
            format!("[[axis]]\nname = \"{n}\"\n{own}\n")
        })
        .collect();
    chain_tracks_like_sim("c12", &robot, &names);
}

#[test]
#[ignore = "needs root, iproute2 and network namespaces (veth); .ci/run runs it"]
fn killing_the_device_of_a_chain_of_four_puts_every_axis_in_the_safe_state() {
    require_privileges();
    let _one = serial();
    let link = Link::create("ck");
    let dir = tempfile::tempdir().unwrap();
    let robot = dir.path().join("robot.toml");
    std::fs::write(&robot, CHAIN_ROBOT).unwrap();
    let cfg = robot.to_str().unwrap();
    let mut device = link.device_with(&["--config", cfg]);
    let p = format!("e{}ck", std::process::id());
    let rec = dir.path().join("rec");
    let log = std::fs::File::create(dir.path().join("up.log")).unwrap();
    // As in [`run_and_break`]: 5 s, the device killed after 3000 cycles.
    let args = ["--duration", "5", "--backend", "ethercat", "--interface", &link.master_if, "--config", cfg];
    let up = link.up(&up_args(&p, &rec, &args)).stdout(Stdio::null()).stderr(log).spawn().expect("sea up");
    wait_for_cycle(&p, 3000);
    device.kill().unwrap();
    device.wait().unwrap();
    let status = wait_bounded(up);
    let log = std::fs::read_to_string(dir.path().join("up.log")).unwrap_or_default();
    assert!(status.success(), "sea up exits cleanly after the fault: {log}");
    for name in CHAIN_AXES {
        let (config, states) = states(&rec.join(format!("{name}.rec")));
        assert_safe_after_the_break(&config, &states, &log);
    }
}
