//! `sea experiment paper`: every experiment of docs/design/control.md section 5 in one
//! command, written as `report.md` with tables and figures, plus
//! `results.json` with every run's summary.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use anyhow::Context;
use sea_core::config::{ControllerKind, ObserverKind, ScenarioName};
use sea_core::Config;
use serde::Serialize;

use crate::sim::plots::{colors, line_chart, Series};
use crate::sim::run::{points, run, Run, RunSummary};

/// Regulation poles of the paper, rad/s.
pub const REGULATION_POLES: [f64; 4] = [-75.0, -75.0, -100.0, -100.0];
/// Tracking poles of the paper, rad/s.
pub const TRACKING_POLES: [f64; 4] = [-120.0, -120.0, -125.0, -125.0];

/// One controller setting in a comparison.
#[derive(Debug, Clone)]
struct Contender {
    label: String,
    kind: ControllerKind,
    g: f64,
    observer: ObserverKind,
}

/// The ESO's bandwidth in the report, rad/s (its u noise about the seed DOb's at g = 500).
pub const ESO_G: f64 = 1000.0;

/// DF+DOb (the seed's form) at each g, DF with the ESO at [`ESO_G`], the baselines.
fn contenders(gs: &[f64]) -> Vec<Contender> {
    let df = |label: String, g, observer| Contender { label, kind: ControllerKind::Dfdob, g, observer };
    let mut v: Vec<Contender> = gs.iter().map(|&g| df(format!("DF+DOb g={g}"), g, ObserverKind::Dob)).collect();
    v.push(df(format!("DF+ESO g={ESO_G}"), ESO_G, ObserverKind::Eso));
    for (kind, label) in
        [(ControllerKind::Pid, "PID+FF"), (ControllerKind::Cascade, "cascade"), (ControllerKind::Vdob, "velocity DOb")]
    {
        v.push(Contender { label: label.into(), kind, g: gs[0], observer: ObserverKind::Dob });
    }
    v
}

/// A robustness case: a name and the plant changes (config overrides).
struct Perturbation {
    name: &'static str,
    sets: &'static [&'static str],
}

const PERTURBATIONS: &[Perturbation] = &[
    Perturbation { name: "nominal", sets: &[] },
    Perturbation { name: "m2 +50 %", sets: &["plant.model.m2_kgm2=6.0e-6"] },
    Perturbation { name: "m2 -50 %", sets: &["plant.model.m2_kgm2=2.0e-6"] },
    Perturbation { name: "k +20 %", sets: &["plant.model.k_nm_per_rad=0.168"] },
    Perturbation { name: "k -20 %", sets: &["plant.model.k_nm_per_rad=0.112"] },
    Perturbation { name: "Coulomb 0.5 mN m", sets: &["plant.coulomb_nm=0.0005", "plant.breakaway_nm=0.0008"] },
    Perturbation { name: "saturation 12 mN m", sets: &["plant.tau_max_nm=0.012", "controller.u_max_nm=0.012"] },
    Perturbation { name: "noise x4", sets: &["plant.encoder.noise_std_rad=8e-5"] },
    Perturbation {
        name: "combined",
        sets: &[
            "plant.model.m2_kgm2=6.0e-6",
            "plant.model.k_nm_per_rad=0.112",
            "plant.coulomb_nm=0.0005",
            "plant.breakaway_nm=0.0008",
        ],
    },
];

/// Everything `results.json` holds.
#[derive(Debug, Serialize)]
pub struct Results {
    /// Every run: section, case, controller label and summary.
    pub runs: Vec<ResultRow>,
}

/// One run of the report.
#[derive(Debug, Serialize)]
pub struct ResultRow {
    /// Section (regulation, tracking, robustness).
    pub section: String,
    /// Case within the section.
    pub case: String,
    /// Controller label.
    pub controller: String,
    /// Identity and metrics of the run.
    pub summary: RunSummary,
}

fn configure(
    base: &Config,
    scenario: ScenarioName,
    poles: [f64; 4],
    c: &Contender,
    sets: &[&str],
) -> anyhow::Result<Config> {
    let mut cfg = base.with_sets(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>())?;
    cfg.scenario.name = scenario;
    cfg.controller.kind = c.kind;
    cfg.controller.poles_rad_s = poles;
    cfg.observer.bandwidth_rad_s = c.g;
    cfg.observer.kind = c.observer;
    cfg.validate()?;
    Ok(cfg)
}

/// Closing section: the ratios that answer "does DF+DOb beat the baselines, where, by how much".
fn summarize_findings(md: &mut String, rows: &[ResultRow]) {
    let err = |case: &str, controller: &str| {
        rows.iter()
            .find(|r| r.case == case && r.controller == controller)
            .map(|r| r.summary.metrics.rms_error_sensed_nm)
    };
    let _ = writeln!(md, "## 4. Findings\n");
    let _ = writeln!(
        md,
        "Baseline error / DF error, with the seed's DOb (g = 1000 rad/s) and with the ESO (g = {ESO_G} rad/s); \
         above 1 means DF is better.\n"
    );
    let _ = writeln!(md, "| case | observer | PID+FF | cascade | velocity DOb |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    for case in [
        "5 Hz sine: nominal",
        "5 Hz sine: Coulomb 0.5 mN m",
        "5 Hz sine: combined",
        "steps: nominal",
        "steps: Coulomb 0.5 mN m",
        "steps: combined",
    ] {
        for (observer, label) in [("DOb", "DF+DOb g=1000".to_string()), ("ESO", format!("DF+ESO g={ESO_G}"))] {
            let Some(df) = err(case, &label) else { continue };
            let cells: Vec<String> = ["PID+FF", "cascade", "velocity DOb"]
                .iter()
                .map(|b| err(case, b).map(|e| format!("{:.2}", e / df)).unwrap_or_else(|| "—".into()))
                .collect();
            let _ = writeln!(md, "| {case} | {observer} | {} |", cells.join(" | "));
        }
    }
    let _ = writeln!(
        md,
        "\nWhere the plant departs from the model in ways no linear gain set anticipates (Coulomb/Stribeck \
         friction, and the combined case with m2 +50 %, k -20 % and friction), the DOb-based controller is \
         better than every tuned baseline, by the factors above (least against the velocity-loop DOb, which \
         has a disturbance observer of its own). On a well-modelled plant the baselines, tuned on exactly \
         that plant, are better: the DOb at g = 1000 rad/s differentiates the quantised encoder signals and \
         its noise (see \"u noise\") dominates the error; g = 500 rad/s halves it. The ESO \
         (`observer.kind = \"eso\"`: velocities and disturbances from the angles only, its velocities fed \
         back too) at the same g does not pass the difference quotient's noise on: compare the two rows \
         of each case.\n"
    );
}

fn mnm(v: f64) -> String {
    format!("{:.4}", v * 1e3)
}

fn opt_ms(v: Option<f64>) -> String {
    v.map(|s| format!("{:.0}", s * 1e3)).unwrap_or_else(|| "—".into())
}

/// Run everything and write `report.md`, `results.json` and the figures into `dir`.
pub fn paper(base: &Config, dir: &Path) -> anyhow::Result<Results> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut md = String::new();
    let mut rows = Vec::new();
    let _ = writeln!(md, "# Robust force control of an SEA: differential flatness + disturbance observer\n");
    let _ = writeln!(
        md,
        "Generated by `sea experiment paper`. Simulated laboratory actuator (docs/design/control.md section 1) at T = {} ms, \
         16-bit encoders with white noise ({} rad), velocities from filtered differences ({} Hz), link against a \
         sponge ({} N m/rad from q2 = {} rad) and a metal stop ({} N m/rad from q2 = {} rad). Torques in mN m. \
         Baselines tuned by `sea tune` on the nominal plant with the same sensing (config/baselines.toml). \
         \"u noise\" is the RMS of the 100 Hz high-pass of the control torque.\n",
        base.timing.sample_period_s * 1e3,
        base.plant.encoder.noise_std_rad,
        base.plant.encoder.velocity_filter_hz,
        base.plant.environment.sponge_stiffness_nm_per_rad,
        base.plant.environment.sponge_q2_rad,
        base.plant.environment.metal_stiffness_nm_per_rad,
        base.plant.environment.metal_q2_rad,
    );

    // 1. Regulation
    let _ = writeln!(md, "## 1. Regulation: steps 0.25 … 15 mN m, poles {{-75,-75,-100,-100}}\n");
    let reg = contenders(&[1000.0, 100.0]);
    let mut reg_runs = Vec::new();
    for c in &reg {
        let cfg = configure(base, ScenarioName::Steps, REGULATION_POLES, c, &[])?;
        reg_runs.push((c.clone(), run(&cfg)?));
    }
    let _ = writeln!(md, "| controller | RMS error | max error | steady-state error | settling mean [ms] | settling max [ms] | u noise |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    for (c, r) in &reg_runs {
        let m = &r.summary.metrics;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            c.label,
            mnm(m.rms_error_nm),
            mnm(m.max_error_nm),
            mnm(m.steady_state_error_nm.unwrap_or(f64::NAN)),
            opt_ms(m.settling_time_mean_s),
            opt_ms(m.settling_time_max_s),
            mnm(m.u_noise_rms_nm)
        );
        rows.push(ResultRow {
            section: "regulation".into(),
            case: "steps".into(),
            controller: c.label.clone(),
            summary: r.summary.clone(),
        });
    }
    let trace_of = |runs: &[(Contender, Run)], i: usize| runs[i].1.trace.clone();
    let (df_hi, df_lo) = (trace_of(&reg_runs, 0), trace_of(&reg_runs, 1));
    line_chart(
        &dir.join("regulation_force.png"),
        "Regulation: spring torque",
        "t [s]",
        "torque [mN m]",
        &[
            Series { label: "F_des", points: points(&df_hi, |s| s.f_des_nm * 1e3), color: colors::REFERENCE },
            Series { label: "DF+DOb g=1000", points: points(&df_hi, |s| s.f_spring_nm * 1e3), color: colors::A },
            Series { label: "DF+DOb g=100", points: points(&df_lo, |s| s.f_spring_nm * 1e3), color: colors::B },
        ],
    )?;
    line_chart(
        &dir.join("regulation_d2.png"),
        "Regulation: link-side disturbance estimate vs contact torque",
        "t [s]",
        "torque [mN m]",
        &[
            Series {
                label: "contact torque (true)",
                points: points(&df_hi, |s| s.f_ext_nm * 1e3),
                color: colors::REFERENCE,
            },
            Series { label: "d2^ g=1000", points: points(&df_hi, |s| s.d2_hat_nm * 1e3), color: colors::A },
            Series { label: "d2^ g=100", points: points(&df_lo, |s| s.d2_hat_nm * 1e3), color: colors::B },
        ],
    )?;
    let _ = writeln!(md, "\n![force](regulation_force.png)\n\n![d2](regulation_d2.png)\n");
    let _ = writeln!(
        md,
        "The link meets the sponge from the first step and the metal stop from about {:.0} mN m on; \
         d2^ follows the contact torque, faster and noisier at g = 1000 rad/s.\n",
        base.plant.environment.sponge_stiffness_nm_per_rad
            * (base.plant.environment.metal_q2_rad - base.plant.environment.sponge_q2_rad)
            * 1e3
    );

    // 2. Tracking
    let _ = writeln!(md, "## 2. Tracking: F_des = 7 + 3 sin(2 pi f t) mN m, poles {{-120,-120,-125,-125}}\n");
    for (scenario, f) in [(ScenarioName::Sine1Hz, 1), (ScenarioName::Sine5Hz, 5)] {
        let track = contenders(&[1000.0, 100.0]);
        let mut runs = Vec::new();
        for c in &track {
            let cfg = configure(base, scenario, TRACKING_POLES, c, &[])?;
            runs.push((c.clone(), run(&cfg)?));
        }
        let _ = writeln!(md, "### {f} Hz\n");
        let _ = writeln!(md, "| controller | RMS error | max error | u RMS | u noise | range of y [rad] |");
        let _ = writeln!(md, "|---|---|---|---|---|---|");
        for (c, r) in &runs {
            let m = &r.summary.metrics;
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {:.4} |",
                c.label,
                mnm(m.rms_error_nm),
                mnm(m.max_error_nm),
                mnm(m.u_rms_nm),
                mnm(m.u_noise_rms_nm),
                m.flat_output_range_rad
            );
            rows.push(ResultRow {
                section: "tracking".into(),
                case: format!("sine {f} Hz"),
                controller: c.label.clone(),
                summary: r.summary.clone(),
            });
        }
        let (hi, lo) = (trace_of(&runs, 0), trace_of(&runs, 1));
        let tail = |t: &[crate::sim::harness::Sample]| -> Vec<crate::sim::harness::Sample> {
            let end = t.last().map(|s| s.t_s).unwrap_or(0.0);
            t.iter().filter(|s| s.t_s >= end - 2.0).copied().collect()
        };
        let (hi, lo) = (tail(&hi), tail(&lo));
        type Column = fn(&crate::sim::harness::Sample) -> f64;
        let figures: [(&str, &str, &str, Column); 3] = [
            ("force", "spring torque", "torque [mN m]", |s| s.f_spring_nm * 1e3),
            ("u", "control torque u", "u [mN m]", |s| s.u_nm * 1e3),
            ("y", "flat output y", "y [rad]", |s| s.y_rad),
        ];
        for (name, title, unit, f_of) in figures {
            let file = format!("tracking_{f}hz_{name}.png");
            let mut series = Vec::new();
            if name == "force" {
                series.push(Series {
                    label: "F_des",
                    points: points(&hi, |s| s.f_des_nm * 1e3),
                    color: colors::REFERENCE,
                });
            }
            series.push(Series { label: "g=1000", points: points(&hi, f_of), color: colors::A });
            series.push(Series { label: "g=100", points: points(&lo, f_of), color: colors::B });
            line_chart(&dir.join(&file), &format!("{f} Hz: {title} (last 2 s)"), "t [s]", unit, &series)?;
            let _ = writeln!(md, "\n![{name}]({file})");
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(
        md,
        "The flat output y is the link trajectory the references are built on; with the link in contact, \
         a faster DOb attributes more of the contact torque to d2^ and y moves less.\n"
    );

    // 3. Robustness
    let _ = writeln!(md, "## 3. Robustness: true plant differs from the nominal model\n");
    let _ = writeln!(
        md,
        "RMS of F_des - k_nom (q1 - q2), in mN m: the force the controller can know (with k mismatched, the true \
         torque differs by the calibration error k_true/k_nom for every controller alike). In brackets: the \
         baseline's error as a multiple of the DF+DOb error at g = 1000 rad/s.\n"
    );
    let robust = contenders(&[1000.0, 500.0]);
    for (scenario, poles, title) in
        [(ScenarioName::Sine5Hz, TRACKING_POLES, "5 Hz sine"), (ScenarioName::Steps, REGULATION_POLES, "steps")]
    {
        let _ = writeln!(md, "### {title}\n");
        let header: Vec<&str> = robust.iter().map(|c| c.label.as_str()).collect();
        let _ = writeln!(md, "| case | {} |", header.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(robust.len()));
        for p in PERTURBATIONS {
            let mut cells = Vec::new();
            let mut reference = f64::NAN;
            for (i, c) in robust.iter().enumerate() {
                let cfg = configure(base, scenario, poles, c, p.sets)?;
                let r = run(&cfg)?;
                let e = r.summary.metrics.rms_error_sensed_nm;
                if i == 0 {
                    reference = e;
                }
                let stable = match (&r.summary.trip, r.summary.metrics.stable) {
                    (Some(_), _) => " (tripped)",
                    (None, false) => " (unstable)",
                    (None, true) => "",
                };
                cells.push(if i == 0 {
                    format!("{}{stable}", mnm(e))
                } else {
                    format!("{} ({:.1}x){stable}", mnm(e), e / reference)
                });
                rows.push(ResultRow {
                    section: "robustness".into(),
                    case: format!("{title}: {}", p.name),
                    controller: c.label.clone(),
                    summary: r.summary,
                });
            }
            let _ = writeln!(md, "| {} | {} |", p.name, cells.join(" | "));
        }
        let _ = writeln!(md);
    }
    summarize_findings(&mut md, &rows);
    fs::write(dir.join("report.md"), md).context("writing report.md")?;
    let results = Results { runs: rows };
    fs::write(dir.join("results.json"), serde_json::to_string_pretty(&results)? + "\n")
        .context("writing results.json")?;
    Ok(results)
}
