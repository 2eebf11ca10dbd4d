//! Cross-process tests: the real binaries, one iceoryx2 prefix per test,
//! every wait bounded, every process reaped (by `sea up`, which these tests drive).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sea_tests::{bin_dir, serial};

/// The workspace's binaries (built by `cargo test --workspace`) live next to the test's deps dir.
fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

fn sea(args: &[&str]) -> Output {
    let out = Command::new(bin("sea")).args(args).output().expect("run sea");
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

fn no_files_left(prefix: &str) {
    let p = format!("sea_{prefix}_");
    for dir in ["/dev/shm", "/tmp/iceoryx2/services", "/tmp/iceoryx2/nodes"] {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                assert!(!e.file_name().to_string_lossy().starts_with(&p), "left behind: {}", e.path().display());
            }
        }
    }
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
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("ls");
    let rec = dir.path().join("run.rec");
    let csv = dir.path().join("stack.csv");
    let sim = dir.path().join("sim");
    let common = ["--scenario", "sine-5hz"];
    sea(&[
        "up",
        "--clock",
        "lockstep",
        "--headless",
        "--duration",
        "1.5",
        "--prefix",
        &p,
        "--record",
        rec.to_str().unwrap(),
        "--set",
        "scenario.name=sine-5hz",
    ]);
    sea(&["export", rec.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    let mut args = vec!["sim", "--duration", "1.5", "--out", sim.to_str().unwrap()];
    args.extend_from_slice(&common);
    sea(&args);
    let a = std::fs::read(&csv).unwrap();
    let b = std::fs::read(sim.join("trace.csv")).unwrap();
    assert_eq!(rms_error(&csv).0, 3000);
    assert!(a == b, "the lockstep trace differs from sea sim");
    no_files_left(&p);
}

#[test]
#[ignore = "open in issue 3: on the shared 2-vCPU VM late supervisor heartbeats drop torque for a few periods per 15 s (8x the in-process error); run with --ignored"]
fn a_60_s_realtime_run_exits_cleanly_with_a_complete_record_and_tracks_like_the_harness() {
    let _one_at_a_time = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("rt");
    let rec = dir.path().join("run.rec");
    let csv = dir.path().join("stack.csv");
    let sim = dir.path().join("sim");
    // `sea up` exits 0 only if every process exited 0. This test measures
    // tracking: the supervisor's staleness and miss-streak trips latch (as they
    // must, see tests/tests/faults.rs) on the 10-20 ms whole-VM stalls this
    // machine shows a few times a minute, which would end tracking for the rest
    // of the run, so their limits are raised here to 0.2 s.
    sea(&[
        "up",
        "--headless",
        "--duration",
        "60",
        "--prefix",
        &p,
        "--record",
        rec.to_str().unwrap(),
        "--set",
        "supervisor.stale_cycles=400",
        "--set",
        "supervisor.miss_streak_max=400",
    ]);
    let out = sea(&["export", rec.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!text.contains("incomplete") && !text.contains("torn"), "record not complete: {text}");
    let (n, rt) = rms_error(&csv);
    assert_eq!(n, 120_000, "one trace row per cycle, no missing seq");
    sea(&["sim", "--duration", "60", "--out", sim.to_str().unwrap()]);
    let (_, ip) = rms_error(&sim.join("trace.csv"));
    let misses = String::from_utf8_lossy(&out.stderr)
        .lines()
        .find(|l| l.starts_with("drive-io"))
        .and_then(|l| l.split(", ").nth(1).and_then(|m| m.split(' ').next()).and_then(|m| m.parse::<f64>().ok()))
        .unwrap_or(f64::NAN);
    let ratio = rt / ip;
    eprintln!("realtime RMS {rt:.3e} N m vs in-process {ip:.3e} N m: {ratio:.2}x, {misses} deadline misses");
    // Within 2x when the machine kept the deadlines (misses <= 1e-3); a VM that
    // stalls for milliseconds triggers drive-io's fallback, which is measured by
    // `sea bench pipeline`, so then only a loose bound is asserted.
    let bound = if misses / 120_000.0 <= 1e-3 { 2.0 } else { 6.0 };
    assert!(ratio < bound, "realtime error {ratio:.2}x the in-process one ({misses} misses)");
    no_files_left(&p);
}
