//! The real dashboard in a pseudo-terminal: `sea up` opens it on the stack;
//! keys raise the DOb bandwidth (the record shows the observer applied it,
//! with the force continuous across each change; the trade-off figures next
//! to g change), then e-stop and reset.
//! One iceoryx2 prefix, bounded waits, every process reaped by `sea up`.

use std::io::{Read, Write};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use portable_pty::{native_pty_system, CommandBuilder, PtySize};
use sea::stack::faults::runs;

use sea::record::trips::trips;
use sea::stack::armed::keep_armed;
use sea::stack::host_stall::host_stall;

use crate::support::{no_files_left, sea_exe, serial, watch};

/// The u noise the trade-off line shows (`err E noise N d^ D mNm rms 2s`), mN m.
fn u_noise_on(screen: &Arc<Mutex<vt100::Parser>>) -> Option<f64> {
    let contents = screen.lock().unwrap().screen().contents();
    let line = contents.lines().find(|l| l.contains("mNm rms 2s"))?;
    let after = line.split("noise ").nth(1)?;
    after.split_whitespace().next()?.parse().ok()
}

/// Wait until the screen (as a terminal emulator shows it) contains `text` (bounded).
fn wait_for(screen: &Arc<Mutex<vt100::Parser>>, text: &str, timeout: Duration) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if screen.lock().unwrap().screen().contents().contains(text) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

#[test]
fn the_dashboard_raises_the_bandwidth_without_a_kick_then_estops_and_resets() {
    let _g = serial();
    let prefix = format!("d{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("dash.rec");
    let pty = native_pty_system().openpty(PtySize { rows: 30, cols: 100, pixel_width: 0, pixel_height: 0 }).unwrap();
    let mut cmd = CommandBuilder::new(sea_exe());
    for a in ["up", "--prefix", &prefix, "--duration", "60", "--no-rt", "--record"] {
        cmd.arg(a);
    }
    cmd.arg(&record);
    cmd.args(["--set", "scenario.name=\"sine-1hz\""]);
    let mut child = pty.slave.spawn_command(cmd).unwrap();
    drop(pty.slave);
    let screen = Arc::new(Mutex::new(vt100::Parser::new(30, 100, 0)));
    let mut reader = pty.master.try_clone_reader().unwrap();
    let sink = screen.clone();
    // Drain the terminal continuously: a full pty would block the dashboard.
    let drain = std::thread::spawn(move || {
        let mut buf = [0u8; 8192];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 {
                break;
            }
            sink.lock().unwrap().process(&buf[..n]);
        }
    });
    let mut keys = pty.master.take_writer().unwrap();
    let mut press = |k: &str| {
        keys.write_all(k.as_bytes()).unwrap();
        keys.flush().unwrap();
    };
    // Beside the dashboard, an operator who resets an explained trip of the
    // host's (a stall beyond its budget) before each step, as a user would.
    let mut op = watch(&prefix, "dashop", Instant::now());
    let armed = |op: &mut sea::operator::Operator| keep_armed(op, Duration::from_secs(60)).expect("torque on");
    armed(&mut op);
    assert!(wait_for(&screen, "ENABLED", Duration::from_secs(60)), "the dashboard shows the running stack");
    std::thread::sleep(Duration::from_millis(700));
    armed(&mut op);
    // Next to g: the RMS error, u noise and disturbance size of the last 2 s.
    assert!(wait_for(&screen, "mNm rms 2s", Duration::from_secs(5)), "{}", screen.lock().unwrap().screen().contents());
    let noise_before = u_noise_on(&screen).expect("a u noise figure on screen");
    for _ in 0..3 {
        press("k");
        std::thread::sleep(Duration::from_millis(400));
    }
    let applied = wait_for(&screen, "applied at cycle", Duration::from_secs(5));
    assert!(applied, "the panel shows the change applied:\n{}", screen.lock().unwrap().screen().contents());
    // A higher g costs u noise: the figure moves (bounded wait: the window is 2 s).
    let end = Instant::now() + Duration::from_secs(3);
    let mut noise_after = noise_before;
    while Instant::now() < end && noise_after == noise_before {
        std::thread::sleep(Duration::from_millis(100));
        noise_after = u_noise_on(&screen).unwrap_or(noise_before);
    }
    assert!(noise_after != noise_before, "u noise {noise_before} mN m did not change with g");
    // `l` turns the scenario repeat off; the controller answers.
    press("l");
    let answered = wait_for(&screen, "repeat off: applied", Duration::from_secs(5));
    assert!(answered, "repeat toggled:\n{}", screen.lock().unwrap().screen().contents());
    assert!(wait_for(&screen, "once [l]", Duration::from_secs(1)), "{}", screen.lock().unwrap().screen().contents());
    armed(&mut op);
    press("e");
    assert!(wait_for(&screen, "TRIPPED", Duration::from_secs(5)), "e-stop shown");
    std::thread::sleep(Duration::from_millis(300));
    press("r");
    let answered = wait_for(&screen, "Reset: done", Duration::from_secs(5));
    assert!(answered, "reset answered:\n{}", screen.lock().unwrap().screen().contents());
    std::thread::sleep(Duration::from_millis(500));
    // Ctrl-C in the dashboard stops every process.
    press("\x03");
    let end = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "sea up did not end");
        std::thread::sleep(Duration::from_millis(50));
    };
    drop(keys);
    drop(pty.master);
    let _ = drain.join();
    assert!(status.success(), "sea up: {status:?}");

    let rec = sea::record::read(&record).unwrap();
    let run = &runs(&rec)[0];
    // The observer applied 500 -> three log steps up.
    let expected = tui::input::step_bandwidth(
        tui::input::step_bandwidth(tui::input::step_bandwidth(500.0, 1, 2000.0), 1, 2000.0),
        1,
        2000.0,
    );
    let mut changes = Vec::new();
    let mut last = None;
    for e in run.predictions.values() {
        if last.is_some_and(|g| g != e.bandwidth_rad_s) {
            changes.push(e.seq);
        }
        last = Some(e.bandwidth_rad_s);
    }
    assert_eq!(changes.len(), 3, "three bandwidth changes: {changes:?}");
    assert!((last.unwrap() - expected).abs() < 1e-9, "final g {last:?} vs {expected}");
    // The force is continuous across each change: the largest cycle-to-cycle
    // step of the spring torque within 25 ms of it is no larger than twice the
    // largest in the 0.5 s before. (Judged where the host held no role up
    // around the change, and no trip of its own had torque off.)
    let f = |k: u64| run.states.get(&k).map(|s| s.truth[4]);
    let step = |k: u64| Some((f(k + 1)? - f(k)?).abs());
    let config = sea_core::Config::load(None, &[]).unwrap();
    let period_ns = config.timing.period_ns();
    let stale_ns = u64::from(config.supervisor.stale_cycles) * period_ns;
    let latched = trips(&run.safeties, config.timing.sample_period_s);
    for &k in &changes {
        let stall = host_stall(run, k - 50, k + 50, None, stale_ns, period_ns);
        let off = latched.iter().find(|t| (k - 1000..k + 50).any(|j| t.covers(j)));
        if stall.is_some() || off.is_some() {
            eprintln!("the change at {k} is not judged: {stall:?} {off:?}");
            continue;
        }
        let around = (k - 50..k + 50).filter_map(step).fold(0.0_f64, f64::max);
        let before = (k - 1000..k - 50).filter_map(step).fold(0.0_f64, f64::max);
        assert!(around <= 2.0 * before + 1e-6, "force step {around} N m at the change at {k} (before: {before})");
    }
    // E-stop tripped (code 9) and the reset enabled torque again.
    let trip = run.safeties.iter().position(|h| h.trip_code == 9).expect("e-stop recorded");
    assert!(run.safeties[trip..].iter().any(|h| h.enable == 1), "enabled again after the reset");
}

/// `sea up` with its dashboard in a pseudo-terminal (no duration: it runs
/// until stopped); the terminal, the child, the screen and the drain thread.
struct Terminal {
    master: Box<dyn portable_pty::MasterPty + Send>,
    child: Box<dyn portable_pty::Child + Send + Sync>,
    screen: Arc<Mutex<vt100::Parser>>,
    drain: std::thread::JoinHandle<()>,
    /// Ask the drain to let go of its end of the terminal (after its next read).
    let_go: Arc<std::sync::atomic::AtomicBool>,
}

fn sea_up_in_a_terminal(prefix: &str, record: &std::path::Path) -> Terminal {
    let pty = native_pty_system().openpty(PtySize { rows: 30, cols: 100, pixel_width: 0, pixel_height: 0 }).unwrap();
    let mut cmd = CommandBuilder::new(sea_exe());
    for a in ["up", "--prefix", prefix, "--no-rt", "--skip-doctor", "--record"] {
        cmd.arg(a);
    }
    cmd.arg(record);
    let child = pty.slave.spawn_command(cmd).unwrap();
    drop(pty.slave);
    let screen = Arc::new(Mutex::new(vt100::Parser::new(30, 100, 0)));
    let mut reader = pty.master.try_clone_reader().unwrap();
    let sink = screen.clone();
    let let_go = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop = let_go.clone();
    let drain = std::thread::spawn(move || {
        let mut buf = [0u8; 8192];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 || stop.load(std::sync::atomic::Ordering::Relaxed) {
                break;
            }
            sink.lock().unwrap().process(&buf[..n]);
        }
    });
    Terminal { master: pty.master, child, screen, drain, let_go }
}

/// `sea up` in a terminal on a prefix of its own (`tag` and this process's
/// id), recording into a temporary directory, once the dashboard shows
/// ENABLED: the prefix, the directory (kept while it lives), the record.
fn enabled_terminal(tag: &str) -> (String, tempfile::TempDir, std::path::PathBuf, Terminal) {
    let prefix = format!("{tag}{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join(format!("{tag}.rec"));
    let t = sea_up_in_a_terminal(&prefix, &record);
    assert!(
        wait_for(&t.screen, "ENABLED", Duration::from_secs(60)),
        "{}",
        t.screen.lock().unwrap().screen().contents()
    );
    (prefix, dir, record, t)
}

/// Wait (bounded) for `child` to exit.
fn exit_of(child: &mut Box<dyn portable_pty::Child + Send + Sync>, within: Duration) -> portable_pty::ExitStatus {
    let end = Instant::now() + within;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!("sea up did not stop within {within:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The record was finished in order (its end frame is there) and the drive
/// went to its safe state at the end (the last state says the run ended).
fn finished_in_order(record: &std::path::Path) {
    let rec = sea::record::read(record).unwrap();
    assert!(rec.complete && !rec.torn, "the record was not finished: {}", rec.condition());
    let last = rec.frames.iter().rev().find_map(|f| match f {
        sea::record::Frame::State(s) => Some(*s),
        _ => None,
    });
    assert!(last.is_some_and(|s| s.flags & sea_core::msg::STATE_FLAG_END != 0), "drive-io's last state: {last:?}");
}

#[test]
fn closing_the_terminal_of_sea_up_is_an_orderly_stop_that_leaves_nothing() {
    let _g = serial();
    let (prefix, _dir, record, t) = enabled_terminal("hup");
    let Terminal { master, mut child, screen: _, drain, let_go } = t;
    // The terminal goes away, every end of it (the dashboard draws every
    // frame, so the drain's read returns and it lets go): the kernel hangs
    // the terminal up and sends SIGHUP to its processes.
    let_go.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = drain.join();
    drop(master);
    let status = exit_of(&mut child, Duration::from_secs(20));
    assert!(status.success(), "sea up after SIGHUP: {status:?}");
    finished_in_order(&record);
    no_files_left(&prefix);
}

#[test]
fn ctrl_c_in_the_dashboard_stops_every_process() {
    let _g = serial();
    let (prefix, _dir, record, t) = enabled_terminal("cc");
    let Terminal { master, mut child, screen: _, drain, let_go: _ } = t;
    let mut keys = master.take_writer().unwrap();
    // The dashboard's terminal is raw: Ctrl-C is a key, 0x03, not a signal.
    keys.write_all(b"\x03").unwrap();
    keys.flush().unwrap();
    let status = exit_of(&mut child, Duration::from_secs(20));
    drop(keys);
    drop(master);
    let _ = drain.join();
    assert!(status.success(), "sea up after Ctrl-C in the dashboard: {status:?}");
    finished_in_order(&record);
    no_files_left(&prefix);
}

/// The dashboard shows what drives the axis (an application, its mode and
/// rate) and `b` takes the axis back from it (the application is refused
/// until `b` gives it back).
#[test]
fn the_dashboard_shows_the_application_driving_the_axis_and_b_takes_it_back() {
    let _g = serial();
    let (prefix, _dir, _record, t) = enabled_terminal("src");
    let Terminal { master, mut child, screen, drain, let_go: _ } = t;
    assert!(
        wait_for(&screen, "source: scenario", Duration::from_secs(5)),
        "{}",
        screen.lock().unwrap().screen().contents()
    );
    // An application streams 5 mN m from another thread (references valid for half a second).
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (p, halt) = (prefix.clone(), stop.clone());
    let app = std::thread::spawn(move || {
        let mut c = sea_client::Client::connect(&p, "pty-app").expect("connect");
        c.set_validity(0.5);
        let mut refused = Vec::new();
        while !halt.load(std::sync::atomic::Ordering::Relaxed) {
            c.command(0, sea_client::Reference::force(0.005)).expect("send");
            refused.extend(c.refusals().expect("answers"));
            std::thread::sleep(Duration::from_millis(5));
        }
        refused
    });
    let shown = wait_for(&screen, "source: app `pty-app` force", Duration::from_secs(10));
    assert!(shown, "{}", screen.lock().unwrap().screen().contents());
    let mut keys = master.take_writer().unwrap();
    keys.write_all(b"b").unwrap();
    keys.flush().unwrap();
    let taken = wait_for(&screen, "source: operator (taken back", Duration::from_secs(10));
    assert!(taken, "{}", screen.lock().unwrap().screen().contents());
    std::thread::sleep(Duration::from_millis(300));
    keys.write_all(b"b").unwrap();
    keys.flush().unwrap();
    let again = wait_for(&screen, "source: app `pty-app`", Duration::from_secs(10));
    assert!(again, "{}", screen.lock().unwrap().screen().contents());
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let refused = app.join().unwrap();
    keys.write_all(b"\x03").unwrap();
    keys.flush().unwrap();
    let status = exit_of(&mut child, Duration::from_secs(20));
    drop(keys);
    drop(master);
    let _ = drain.join();
    assert!(status.success(), "sea up: {status:?}");
    assert!(
        refused.iter().any(|r| r.reason.contains("the operator took the axis back")),
        "the application was refused while the axis was taken back: {refused:?}"
    );
    no_files_left(&prefix);
}
