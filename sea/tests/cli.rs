//! The `sea` command end to end: outputs, and bad input refused with one
//! line on stderr and exit code 2.

use std::path::Path;
use std::process::{Command, Output};

fn sea(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sea")).args(args).output().expect("run sea")
}

/// Assert exit code 2, exactly one line on stderr, containing `needle`.
fn refused(args: &[&str], needle: &str) {
    let o = sea(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: status {:?}, stderr {err}", o.status);
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: expected one line, got {err:?}");
    assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
}

#[test]
fn gains_prints_one_line_in_state_order() {
    let o = sea(&["gains", "--poles=-75,-75,-100,-100"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.lines().count(), 1);
    assert!(text.starts_with("K = [-1.342522e-1, 5.978250e-4, 1.377879e-1, -5.548690e-4]"), "{text}");
}

#[test]
fn sim_writes_trace_summary_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = sea(&[
        "sim",
        "--scenario",
        "sine-5hz",
        "--controller",
        "dfdob",
        "--dob-bandwidth",
        "500",
        "--poles=-120,-120,-125,-125",
        "--duration",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("t_s,f_des_nm,f_spring_nm,u_nm,d1_hat_nm,d2_hat_nm,y_rad,q1_rad,q2_rad"), "{header}");
    assert_eq!(csv.lines().count(), 1 + 4000, "one row per control sample");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in ["rms_error_nm", "max_error_nm", "u_noise_rms_nm", "steady_state_error_nm", "settling_time_mean_s"] {
        assert!(summary.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(summary["dob_bandwidth_rad_s"], 500.0);
    for png in ["force.png", "control.png", "disturbance.png", "flat.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
}

#[test]
fn steps_summary_has_settling_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("steps");
    let o = sea(&["sim", "--scenario", "steps", "--out", out.to_str().unwrap()]);
    assert!(o.status.success());
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["steps"].as_array().unwrap().len(), 15);
    assert!(s["settling_time_max_s"].as_f64().unwrap() < 1.0);
}

#[test]
fn experiment_paper_writes_a_readable_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let o = sea(&["experiment", "paper", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for section in [
        "## 1. Regulation",
        "## 2. Tracking",
        "### 1 Hz",
        "### 5 Hz",
        "## 3. Robustness",
        "PID+FF",
        "cascade",
        "velocity DOb",
        "g=100",
        "g=1000",
    ] {
        assert!(md.contains(section), "report lacks {section}");
    }
    for line in md.lines().filter(|l| l.starts_with("![")) {
        let file = line.split('(').nth(1).unwrap().trim_end_matches(')');
        assert!(Path::new(&out.join(file)).exists(), "{file} missing");
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert!(results["runs"].as_array().unwrap().len() >= 100);
}

#[test]
fn bad_flags_are_refused_with_one_line() {
    let out = tempfile::tempdir().unwrap();
    let o = out.path().join("x");
    let o = o.to_str().unwrap();
    refused(&["sim", "--out", o, "--dob-bandwidth", "0"], "observer.bandwidth_rad_s");
    refused(&["sim", "--out", o, "--dob-bandwidth", "-5"], "observer.bandwidth_rad_s");
    refused(&["sim", "--out", o, "--dob-bandwidth", "nan"], "observer.bandwidth_rad_s");
    refused(&["sim", "--out", o, "--dob-bandwidth", "1e9"], "observer.bandwidth_rad_s");
    refused(&["sim", "--out", o, "--dob-bandwidth", "fast"], "--dob-bandwidth");
    refused(&["sim", "--out", o, "--poles=-75,-75,100,-100"], "controller.poles_rad_s[2]");
    refused(&["sim", "--out", o, "--poles=-75,-75,-100"], "controller.poles_rad_s");
    refused(&["sim", "--out", o, "--poles=-75,-75,-100,inf"], "controller.poles_rad_s[3]");
    refused(&["sim", "--out", o, "--scenario", "sine-9hz"], "scenario.name");
    refused(&["sim", "--out", o, "--controller", "lqr"], "controller.kind");
    refused(&["sim", "--out", o, "--duration", "-1"], "--duration");
    refused(&["sim", "--out", o, "--frobnicate"], "--frobnicate");
    refused(&["sim"], "--out");
    refused(&["gains", "--poles=1,2,3,4"], "poles");
    // `sea param` parses its poles as the dashboard does (refused before anything is sent).
    refused(&["param", "--poles=-75,-75,-100"], "`-75,-75,-100`: four poles are needed");
    refused(&["param", "--poles=-75,x,-100,-100"], "is not four numbers separated by commas");
    refused(&["up", "--clock", "wall"], "[possible values: realtime, lockstep]");
    assert!(!Path::new(o).exists(), "nothing may be written for refused input");
}

#[test]
fn bad_sets_are_refused_with_one_line() {
    let out = tempfile::tempdir().unwrap();
    let o = out.path().join("x");
    let o = o.to_str().unwrap();
    refused(&["sim", "--out", o, "--set", "plant.model.m2_kgm2=-1"], "plant.model.m2_kgm2");
    refused(&["sim", "--out", o, "--set", "plant.model.m2_kgm2=nan"], "plant.model.m2_kgm2");
    refused(&["sim", "--out", o, "--set", "plant.model.m2_kgm2=heavy"], "plant.model.m2_kgm2");
    refused(&["sim", "--out", o, "--set", "plant.model.m3_kgm2=1"], "unknown key `plant.model.m3_kgm2`");
    refused(&["sim", "--out", o, "--set", "plant.model"], "expected key=value");
    refused(&["sim", "--out", o, "--set", "plant=3"], "is a table");
    refused(&["sim", "--out", o, "--set", "timing.sample_period_s=0"], "timing.sample_period_s");
    refused(&["sim", "--out", o, "--set", "plant.coulomb_nm=0.002"], "plant.breakaway_nm");
    refused(&["sim", "--out", o, "--set", "plant.encoder.velocity_filter_hz=5000"], "Nyquist");
    refused(&["sim", "--out", o, "--set", "plant.environment.metal_q2_rad=-0.1"], "plant.environment.sponge_q2_rad");
    refused(&["sim", "--out", o, "--set", "plant.substeps=0"], "plant.substeps");
    assert!(!Path::new(o).exists());
}

#[test]
fn bad_config_files_are_refused_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("x");
    let o = o.to_str().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let syntax = write("syntax.toml", "[plant\nm2 = 1\n");
    refused(&["sim", "--out", o, "--config", &syntax], "line 1");
    let unknown = write("unknown.toml", "[observer]\nbandwith_rad_s = 100.0\n");
    refused(&["sim", "--out", o, "--config", &unknown], "bandwith_rad_s");
    let range = write("range.toml", "[observer]\nbandwidth_rad_s = -3.0\n");
    refused(&["sim", "--out", o, "--config", &range], "observer.bandwidth_rad_s");
    let wrong_type = write("type.toml", "[controller]\nkind = 3\n");
    refused(&["sim", "--out", o, "--config", &wrong_type], "controller.kind");
    refused(&["sim", "--out", o, "--config", "/nonexistent/sea.toml"], "cannot read config file");
    let good = write("good.toml", "[observer]\nbandwidth_rad_s = 250.0\n");
    let run = sea(&["sim", "--out", o, "--config", &good, "--duration", "0.1"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

#[test]
fn default_config_file_in_the_repo_is_what_the_binary_uses() {
    // Without --config, with the repo's file as --config, and with a copy of
    // it changed in one key: the first two traces are byte-identical, the
    // third differs (so the file is really read, and the built-in defaults are it).
    let dir = tempfile::tempdir().unwrap();
    let repo = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml");
    let text = std::fs::read_to_string(repo).unwrap();
    let changed = dir.path().join("changed.toml");
    let g = text.lines().find(|l| l.starts_with("bandwidth_rad_s")).expect("observer.bandwidth_rad_s in the file");
    std::fs::write(&changed, text.replace(g, "bandwidth_rad_s = 321.0")).unwrap();
    let trace = |name: &str, config: Option<&str>| {
        let o = dir.path().join(name);
        let mut args = vec!["sim", "--out", o.to_str().unwrap(), "--duration", "0.1"];
        if let Some(c) = config {
            args.extend(["--config", c]);
        }
        let run = sea(&args);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        std::fs::read(o.join("trace.csv")).unwrap()
    };
    let built_in = trace("builtin", None);
    assert_eq!(built_in, trace("repo", Some(repo)), "the built-in defaults differ from config/default.toml");
    assert_ne!(built_in, trace("changed", Some(changed.to_str().unwrap())), "--config was not read");
}

/// Least-squares amplitude of the `hz` component of `y(t)`.
fn amplitude_at(t: &[f64], y: &[f64], hz: f64) -> f64 {
    // The mean removed, the in-phase and quadrature sums over whole periods.
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let w = 2.0 * std::f64::consts::PI * hz;
    let (mut s, mut c) = (0.0, 0.0);
    for (&ti, &yi) in t.iter().zip(y) {
        s += (yi - mean) * (w * ti).sin();
        c += (yi - mean) * (w * ti).cos();
    }
    2.0 * s.hypot(c) / y.len() as f64
}

#[test]
fn bode_at_5hz_agrees_with_the_sine_5hz_run_to_a_tenth_of_a_db() {
    let dir = tempfile::tempdir().unwrap();
    let bode = dir.path().join("bode");
    let o = sea(&[
        "bode",
        "--from",
        "5",
        "--to",
        "6",
        "--points",
        "1",
        "--amplitude",
        "0.003",
        "--out",
        bode.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(bode.join("bode.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("controller,g_rad_s,freq_hz,mag_db,phase_deg"));
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!((row[0], row[1], row[2]), ("dfdob", "500", "5"));
    let bode_db: f64 = row[3].parse().unwrap();
    // The same sine through `sea sim`: its amplitude ratio from the trace, over
    // the 10 whole periods after the metrics start (1 s), by correlation.
    let sim = dir.path().join("sim");
    let o = sea(&["sim", "--scenario", "sine-5hz", "--out", sim.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trace = std::fs::read_to_string(sim.join("trace.csv")).unwrap();
    let (mut t, mut f) = (Vec::new(), Vec::new());
    for line in trace.lines().skip(1) {
        let v: Vec<f64> = line.split(',').take(3).map(|x| x.parse().unwrap()).collect();
        if v[0] >= 1.0 && v[0] < 3.0 {
            t.push(v[0]);
            f.push(v[2]);
        }
    }
    let sim_db = 20.0 * (amplitude_at(&t, &f, 5.0) / 0.003).log10();
    assert!((bode_db - sim_db).abs() < 0.1, "bode {bode_db:.4} dB vs sea sim {sim_db:.4} dB");
}

#[test]
fn bode_writes_csv_figure_and_bandwidths_per_controller_and_g() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bode");
    let o = sea(&[
        "bode",
        "--controller",
        "dfdob",
        "--controller",
        "pid",
        "--dob-bandwidth",
        "200",
        "--dob-bandwidth",
        "500",
        "--points",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("bode.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 * 8, "4 curves of 8 points");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let curves = s["curves"].as_array().unwrap();
    assert_eq!(curves.len(), 4);
    for c in curves {
        assert!(c.get("bandwidth_hz").is_some() && c.get("phase_lag_90_hz").is_some(), "{c}");
    }
    // The bandwidth is a frequency within the range, or null: beyond it.
    for c in curves {
        let bw = &c["bandwidth_hz"];
        assert!(bw.is_null() || bw.as_f64().is_some_and(|f| (0.5..=200.0).contains(&f)), "{c}");
    }
    // At 0.5 Hz every loop tracks (0 dB to a few hundredths); g changes only the DF+DOb curve.
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    for r in rows.iter().filter(|r| r[2] == "0.5") {
        let db: f64 = r[3].parse().unwrap();
        assert!(db.abs() < 0.05, "{r:?}");
    }
    let curve =
        |c: &str, g: &str| -> Vec<&str> { rows.iter().filter(|r| r[0] == c && r[1] == g).map(|r| r[3]).collect() };
    assert_eq!(curve("pid", "200"), curve("pid", "500"), "g does not touch the PID");
    assert_ne!(curve("dfdob", "200"), curve("dfdob", "500"), "g shapes the DF+DOb response");
    let png = std::fs::read(out.join("bode.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    refused(&["bode", "--from", "10", "--to", "5", "--out", out.to_str().unwrap()], "--from 10 --to 5");
    refused(&["bode", "--amplitude", "0", "--out", out.to_str().unwrap()], "--amplitude");
}

#[test]
fn bode_on_the_lockstep_stack_is_the_in_process_response_bit_for_bit() {
    // The same sine as a recorded `sea up` (lockstep: deterministic) and in process.
    let dir = tempfile::tempdir().unwrap();
    let row = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["bode", "--from", "20", "--to", "30", "--points", "1", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = sea(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out.join("bode.csv")).unwrap().lines().nth(1).unwrap().to_string()
    };
    let in_process = row("in-process", &[]);
    let stack = row("stack", &["--stack", "--clock", "lockstep", "--no-rt"]);
    assert_eq!(stack, in_process);
    refused(&["bode", "--clock", "lockstep", "--out", dir.path().to_str().unwrap()], "--stack");
}

#[test]
fn sweep_dob_bandwidth_writes_the_trade_off_and_suggests_a_g_with_its_rule() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    let o = sea(&[
        "sweep",
        "dob-bandwidth",
        "--from",
        "300",
        "--to",
        "700",
        "--points",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("g_rad_s,rms_nominal_nm,rms_friction_inertia_nm,rms_combined_sensed_nm,u_noise_nm,bandwidth_hz,delay_margin_cycles")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.iter().map(|r| r[0]).collect::<Vec<_>>(), ["300", "700"]);
    // More g, more u noise: the cost the sweep is there to show.
    let noise = |r: &Vec<&str>| r[4].parse::<f64>().unwrap();
    assert!(noise(&rows[1]) > noise(&rows[0]), "{rows:?}");
    assert_eq!(&std::fs::read(out.join("sweep.png")).unwrap()[1..4], b"PNG");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("suggested g = ") || stdout.contains("no g of the sweep meets the rule"), "{stdout}");
    refused(&["sweep", "dob-bandwidth", "--from", "0", "--out", out.to_str().unwrap()], "--from 0");
}

#[test]
fn identify_on_the_lockstep_stack_finds_the_plant_from_a_wrong_nominal_model() {
    // The plant differs from [nominal] as the tuning issue asks (m2 +40 %, k -15 %, b1 and b2 x2), and
    // the nominal model the run starts from is wrong in every parameter as well.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("identify");
    let truth = [
        ("m1_kgm2", 2.2e-6),
        ("m2_kgm2", 5.6e-6),
        ("k_nm_per_rad", 0.119),
        ("b1_nms_per_rad", 2.36e-4),
        ("b2_nms_per_rad", 1.97e-4),
    ];
    let mut args = vec!["identify", "--clock", "lockstep", "--no-rt", "--link", "free", "--out", out.to_str().unwrap()];
    let sets = [
        "plant.environment.kind=\"free\"",
        "plant.model.m2_kgm2=5.6e-6",
        "plant.model.k_nm_per_rad=0.119",
        "plant.model.b1_nms_per_rad=2.36e-4",
        "plant.model.b2_nms_per_rad=1.97e-4",
        "nominal.m1_kgm2=4e-6",
        "nominal.m2_kgm2=2e-6",
        "nominal.k_nm_per_rad=0.2",
        "nominal.b1_nms_per_rad=5e-5",
        "nominal.b2_nms_per_rad=4e-4",
    ];
    for s in &sets {
        args.extend_from_slice(&["--set", s]);
    }
    let o = sea(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("assumption: the link is free"), "{stdout}");
    // identified.toml is a config file as it is, and holds the plant.
    let toml = std::fs::read_to_string(out.join("identified.toml")).unwrap();
    let config = sea_core::Config::load(Some(&toml), &[]).expect("identified.toml loads as --config");
    let n = &config.nominal;
    let got = [n.m1_kgm2, n.m2_kgm2, n.k_nm_per_rad, n.b1_nms_per_rad, n.b2_nms_per_rad];
    for ((name, want), got) in truth.iter().zip(got) {
        let bound = if name.starts_with('b') { 0.20 } else { 0.03 };
        assert!((got / want - 1.0).abs() <= bound, "{name}: {got} vs {want}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let params = summary["parameters"].as_array().unwrap();
    assert_eq!(params.len(), 5);
    assert!(params.iter().all(|p| p["rel_std_percent"].as_f64().is_some_and(|s| s > 0.0 && s < 5.0)), "{params:?}");
    assert!(summary["fit"]["fit_percent_q1_over_u"].as_f64().unwrap() > 95.0);
    assert_eq!(&std::fs::read(out.join("fit.png")).unwrap()[1..4], b"PNG");
    // The identified model is one `sea sim --config` takes.
    let sim = dir.path().join("sim");
    let o = sea(&["sim", "--config", out.join("identified.toml").to_str().unwrap(), "--out", sim.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // An assumption the simulated environment contradicts is refused, and says what to do.
    refused(&["identify", "--link", "free", "--in-process", "--out", out.to_str().unwrap()], "--link contact");
}

#[test]
fn experiment_quality_scores_dfdob_against_every_baseline_on_the_goal_cases() {
    let dir = tempfile::tempdir().unwrap();
    let card = |name: &str, sets: &[&str]| -> serde_json::Value {
        let out = dir.path().join(name);
        let mut args = vec!["experiment", "quality", "--out", out.to_str().unwrap()];
        for s in sets {
            args.extend_from_slice(&["--set", s]);
        }
        let o = sea(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(std::fs::read_to_string(out.join("quality.md")).unwrap().contains("| nominal | sine-5hz | true |"));
        serde_json::from_str(&std::fs::read_to_string(out.join("quality.json")).unwrap()).unwrap()
    };
    let at_500 = card("g500", &[]);
    let cases = at_500["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 6, "3 plants x (5 Hz sine, steps)");
    for c in cases {
        let (df, ratio) = (c["dfdob_nm"].as_f64().unwrap(), c["ratio"].as_f64().unwrap());
        let best =
            c["baselines_nm"].as_array().unwrap().iter().map(|b| b[1].as_f64().unwrap()).fold(f64::INFINITY, f64::min);
        assert!((ratio - best / df).abs() < 1e-12 && df > 0.0, "{c}");
        assert_eq!(c["met"].as_bool().unwrap(), ratio >= c["target_ratio"].as_f64().unwrap());
        // A k error is a calibration error no controller sees: the combined plant is scored on the sensed error.
        assert_eq!(c["error"] == "sensed", c["plant"].as_str().unwrap().starts_with("combined"), "{c}");
    }
    // At the reference g the u-noise reference is the same run; a higher g is noisier.
    assert_eq!(at_500["u_noise_nm"], at_500["u_noise_reference_nm"]);
    let at_1000 = card("g1000", &["observer.bandwidth_rad_s=1000"]);
    assert!(at_1000["u_noise_nm"].as_f64().unwrap() > at_1000["u_noise_reference_nm"].as_f64().unwrap());
    assert_eq!(at_1000["met"], false);
    // The ratios pinned, with a margin below what was measured (README, "Control quality"), for the
    // default (the seed's DOb at g = 500) and the ESO at g = 1000; cases in the scorecard's order:
    // nominal, friction + inertia, combined, each on the 5 Hz sine then the steps.
    let eso = card("eso", &["observer.kind=\"eso\"", "observer.bandwidth_rad_s=1000.0"]);
    let pinned = [
        (&at_500, [0.33, 1.5, 1.4, 0.65, 1.6, 1.7]), // measured 0.37 1.69 1.59 0.72 1.83 1.89
        (&eso, [0.47, 1.75, 1.45, 0.7, 1.6, 1.8]),   // measured 0.53 1.97 1.60 0.77 1.77 2.03
    ];
    for (card, floors) in pinned {
        for (c, floor) in card["cases"].as_array().unwrap().iter().zip(floors) {
            assert!(c["ratio"].as_f64().unwrap() >= floor, "{c} (pinned: ratio >= {floor})");
        }
    }
    // At the same g the ESO's error is below the seed DOb's on the nominal plant.
    let nominal_sine = |card: &serde_json::Value| card["cases"][0]["dfdob_nm"].as_f64().unwrap();
    assert!(
        nominal_sine(&eso) < 0.8 * nominal_sine(&at_1000),
        "ESO {} vs DOb {}",
        nominal_sine(&eso),
        nominal_sine(&at_1000)
    );
}

/// A 1 s lockstep `sea up` recorded to `dir/run.rec` (stack prefix `tag` + pid).
fn lockstep_record(dir: &Path, tag: &str) -> std::path::PathBuf {
    let rec = dir.join("run.rec");
    let prefix = format!("{tag}{}", std::process::id());
    let up = ["up", "--clock", "lockstep", "--headless", "--duration", "1", "--no-rt", "--prefix", &prefix];
    let o = sea(&[&up[..], &["--record", rec.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    rec
}

#[test]
fn a_damaged_record_exports_every_intact_cycle_bit_for_bit_and_says_what_it_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let rec = lockstep_record(dir.path(), "dmg");
    let export = |file: &Path, csv: &str| {
        let csv = dir.path().join(csv);
        let o = sea(&["export", file.to_str().unwrap(), "--csv", csv.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (String::from_utf8_lossy(&o.stdout).into_owned(), std::fs::read_to_string(csv).unwrap())
    };
    let (clean_out, clean) = export(&rec, "clean.csv");
    assert!(
        !clean_out.contains("damaged") && !clean_out.contains("torn") && !clean_out.contains("no end frame"),
        "{clean_out}"
    );
    // Twelve flipped bytes through the body and one in the first header copy.
    let mut bytes = std::fs::read(&rec).unwrap();
    let n = bytes.len();
    for i in 1..=12 {
        bytes[n * i / 13] ^= 0x5A;
    }
    bytes[40] ^= 0x01;
    let damaged = dir.path().join("damaged.rec");
    std::fs::write(&damaged, &bytes).unwrap();
    let (out, csv) = export(&damaged, "damaged.csv");
    assert!(out.contains("damaged: skipped") && out.contains("header copy"), "{out}");
    let clean_rows: std::collections::HashSet<&str> = clean.lines().collect();
    let rows: Vec<&str> = csv.lines().collect();
    assert!(rows.iter().all(|r| clean_rows.contains(r)), "every exported row is the undamaged one");
    assert!(rows.len() + 13 * 2 >= clean.lines().count(), "{} of {} rows", rows.len(), clean.lines().count());
    // Bad files: one line each.
    let empty = dir.path().join("empty.rec");
    std::fs::write(&empty, b"").unwrap();
    let o = sea(&["export", empty.to_str().unwrap(), "--csv", dir.path().join("e.csv").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.trim_end().lines().count() == 1 && err.contains("is empty"), "{err}");
}

#[test]
fn replay_reports_the_first_divergence_and_the_missing_input() {
    let dir = tempfile::tempdir().unwrap();
    let rec = lockstep_record(dir.path(), "rpl");
    let o = sea(&["replay", rec.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    // The same record without the predictions of cycles 500..510.
    let record = sea::record::read(&rec).unwrap();
    let cut = dir.path().join("cut.rec");
    let mut w = sea::record::RecordWriter::create(&cut, &record.header).unwrap();
    for f in &record.frames {
        if !matches!(f, sea::record::Frame::Prediction(p) if (500..510).contains(&p.seq)) {
            w.frame(f).unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    let o = sea(&["replay", cut.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    eprintln!("{out}");
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("controller: identical for 500 outputs, then cycle 500 differs in"), "{out}");
    assert!(out.contains("why: the prediction of cycle 500, which the controller used, is not in the record"), "{out}");
    assert!(out.contains("observer: identical for") && out.contains("cycles 500..509 are not in the record"), "{out}");
}

/// Four axes with different plants and gains in one config (`[[axis]]`):
/// `sea sim` runs them in the same cycles, and each axis's trace is byte for
/// byte the one `sea sim` gives for that axis alone, written as a plain
/// config. An error in one axis names it; a one-axis command refuses a robot.
#[test]
fn sim_runs_every_axis_and_each_trace_is_that_axis_alone() {
    let dir = tempfile::tempdir().unwrap();
    let top = "[scenario]\nname = \"sine-5hz\"\nduration_s = 1.0\n";
    let axes = [
        ("hip", ""),
        ("knee", "[plant.model]\nm2_kgm2 = 6.0e-6\n[controller]\nkind = \"pid\"\n"),
        ("ankle", "[observer]\nbandwidth_rad_s = 800.0\n[plant]\ncoulomb_nm = 0.0005\nbreakaway_nm = 0.0008\n"),
        (
            "wrist",
            "[controller]\npoles_rad_s = [-120.0, -120.0, -125.0, -125.0]\n[plant.encoder]\nnoise_std_rad = 4.0e-5\n",
        ),
        // A shorter run than the others: its trace ends with its own duration.
        ("elbow", "[scenario]\nduration_s = 0.5\n"),
    ];
    let mut robot = top.to_string();
    for (name, own) in axes {
        robot += &format!("\n[[axis]]\nname = \"{name}\"\n");
        // The same tables, as the axis's sub-tables.
        for line in own.lines() {
            robot += &match line.strip_prefix('[') {
                Some(table) => format!("[axis.{table}\n"),
                None => format!("{line}\n"),
            };
        }
    }
    let file = dir.path().join("robot.toml");
    std::fs::write(&file, &robot).unwrap();
    let all = dir.path().join("all");
    let o = sea(&["sim", "--config", file.to_str().unwrap(), "--out", all.to_str().unwrap()]);
    assert!(o.status.success(), "{robot}\n{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 5, "one line per axis");
    for (name, own) in axes {
        let alone = dir.path().join(format!("{name}.toml"));
        // The axis alone: the top level with its tables (the elbow's scenario keys go into the top's table).
        let text = match own.strip_prefix("[scenario]\n") {
            Some(keys) => format!("{}{keys}", top.replace("duration_s = 1.0\n", "")),
            None => format!("{top}{own}"),
        };
        std::fs::write(&alone, text).unwrap();
        let out = dir.path().join(name);
        let o = sea(&["sim", "--config", alone.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let a = std::fs::read(all.join(name).join("trace.csv")).unwrap();
        let b = std::fs::read(out.join("trace.csv")).unwrap();
        assert!(a == b, "{name}: the robot's trace differs from the axis alone");
    }
    let knee = std::fs::read_to_string(all.join("knee").join("config.toml")).unwrap();
    assert!(knee.contains("kind = \"pid\"") && knee.contains("m2_kgm2 = 0.000006"), "{knee}");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, format!("{robot}\n[[axis]]\nname = \"neck\"\n[axis.observer]\nbandwidth_rad_s = -1.0\n"))
        .unwrap();
    let o = sea(&["sim", "--config", bad.to_str().unwrap(), "--out", dir.path().join("x").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("axis `neck`") && err.contains("observer.bandwidth_rad_s"), "{err}");
    // A command of one axis refuses a robot in one line (`sea up` runs robots: tests/stack.rs).
    let o = sea(&["gains", "--config", file.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("5 axes") && err.contains("runs one axis"), "{err}");
}

/// `sea sim --references FILE`: an application's stream in process. A force
/// stream at 100 Hz takes the axis over from the scenario and holds 4 mN m;
/// an impedance stream follows; a bad row (K beyond its maximum) is refused
/// and counted; its silence at the end takes up the hold. A malformed file is
/// refused before anything runs.
#[test]
fn sim_streams_references_from_a_csv_file() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("refs.csv");
    let mut text = String::from("t_s,mode,f_nm,q_rad,k_nm_per_rad,d_nms_per_rad\n");
    for i in 50..150 {
        text.push_str(&format!("{:.2},force,0.004,,,\n", f64::from(i) * 0.01));
    }
    text.push_str("1.50,impedance,0,0.2,10.0,0\n");
    for i in 151..250 {
        text.push_str(&format!("{:.2},impedance,0,0.2,0.02,0.0002\n", f64::from(i) * 0.01));
    }
    std::fs::write(&csv, text).unwrap();
    let out = dir.path().join("run");
    let o = sea(&["sim", "--scenario", "sine-1hz", "--duration", "3", "--out", out.to_str().unwrap()]);
    assert!(o.status.success());
    let o = sea(&[
        "sim",
        "--scenario",
        "sine-1hz",
        "--duration",
        "3",
        "--references",
        csv.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{said}{}", String::from_utf8_lossy(&o.stderr));
    assert!(said.contains("references: 200 streamed, 1 refused (first: k_nm_per_rad = 10"), "{said}");
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let rows: Vec<Vec<f64>> =
        trace.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect()).collect();
    let at = |t: f64| &rows[(t / 5e-4).round() as usize];
    // Before the stream: the scenario (7 + 3 sin mN m, fading in).
    assert!((at(0.4)[1] - 0.004).abs() > 1e-4, "the scenario before the stream");
    // The force stream: 4 mN m, reached by the spring.
    assert!((at(1.45)[1] - 0.004).abs() < 1e-6, "F_des {} at 1.45 s", at(1.45)[1]);
    assert!((at(1.45)[2] - 0.004).abs() < 2e-4, "spring {} at 1.45 s", at(1.45)[2]);
    // The impedance stream: F_des = K (q_des - q2) - D q2' (through the prefilter, settled).
    let r = at(2.45);
    let expected = 0.02 * (0.2 - r[8]) - 2e-4 * r[10];
    assert!((r[1] - expected).abs() < 2e-4, "impedance F_des {} vs {expected}", r[1]);
    // Silent after 2.49 s + 50 ms: held about where the link was, no trip.
    assert!(rows.iter().all(|r| r[15] == 0.0), "no trip");
    assert!((at(2.99)[8] - at(2.6)[8]).abs() < 0.05, "held");
    std::fs::write(&csv, "t_s,mode\n0.1,push\n").unwrap();
    refused(
        &["sim", "--references", csv.to_str().unwrap(), "--out", out.to_str().unwrap()],
        "line 2, `mode` = `push`: one of disable, hold, force, impedance",
    );
}
