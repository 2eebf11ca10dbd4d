//! `sea experiment quality`: the control-quality scorecard. DF+DOb at the
//! config as it is (one g, one set of observer settings for every case)
//! against every tuned baseline, on the 5 Hz sine and the steps:
//!
//! | plant | error | target |
//! |---|---|---|
//! | nominal | true spring torque | DF+DOb within [`NOMINAL_WITHIN`] of the best baseline |
//! | friction + inertia (k exact) | true | best baseline / DF+DOb >= [`PERTURBED_FACTOR`] |
//! | combined (k -20 % too) | sensed, `F_des - k_nom (q1 - q2)` | the same |
//!
//! and DF+DOb's u noise on the nominal 5 Hz sine no higher than the seed's
//! DOb's at the reference g ([`REFERENCE_G`]) with the rest of the config
//! unchanged. The observer is the config's (`observer.kind`).

use std::fmt::Write as _;

use sea_core::config::{ControllerKind, FeedbackState, ObserverKind, ScenarioName};
use sea_core::Config;
use serde::Serialize;

use crate::lab::sweep::{COMBINED, FRICTION_INERTIA};
use crate::sim::run::run;

/// DF+DOb's error on the nominal plant may be at most this times the best baseline's.
pub const NOMINAL_WITHIN: f64 = 1.2;
/// On the perturbed plants the best baseline's error must be at least this times DF+DOb's.
pub const PERTURBED_FACTOR: f64 = 3.0;
/// The bandwidth of the u-noise reference, rad/s.
pub const REFERENCE_G: f64 = 500.0;

/// The baselines, by name.
const BASELINES: [ControllerKind; 3] = [ControllerKind::Pid, ControllerKind::Cascade, ControllerKind::Vdob];

/// A plant of the scorecard: name, config changes, whether the error is the sensed one.
struct Plant {
    name: &'static str,
    sets: &'static [&'static str],
    sensed: bool,
}

const PLANTS: [Plant; 3] = [
    Plant { name: "nominal", sets: &[], sensed: false },
    Plant { name: "friction + inertia (k exact)", sets: FRICTION_INERTIA, sensed: false },
    Plant { name: "combined (m2 +50 %, k -20 %, friction)", sets: COMBINED, sensed: true },
];

/// One case: a plant and a scenario, every controller's error and the verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    /// Plant.
    pub plant: String,
    /// Scenario.
    pub scenario: String,
    /// Which error: "true" or "sensed".
    pub error: String,
    /// DF+DOb's RMS error, N m.
    pub dfdob_nm: f64,
    /// Each baseline's RMS error, N m.
    pub baselines_nm: Vec<(String, f64)>,
    /// The best baseline.
    pub best: String,
    /// Best baseline's error over DF+DOb's (above 1: DF+DOb is better).
    pub ratio: f64,
    /// The ratio the goal asks for.
    pub target_ratio: f64,
    /// Whether the goal is met.
    pub met: bool,
}

/// The scorecard.
#[derive(Debug, Clone, Serialize)]
pub struct Scorecard {
    /// DF+DOb's bandwidth g, rad/s.
    pub g_rad_s: f64,
    /// The observer (`observer.kind`).
    pub observer: String,
    /// The cases.
    pub cases: Vec<Case>,
    /// DF+DOb's u noise on the nominal 5 Hz sine, N m.
    pub u_noise_nm: f64,
    /// The same at [`REFERENCE_G`], N m.
    pub u_noise_reference_nm: f64,
    /// Every goal met.
    pub met: bool,
}

fn case_config(base: &Config, kind: ControllerKind, scenario: ScenarioName, sets: &[&str]) -> anyhow::Result<Config> {
    let mut c = base.with_sets(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>())?;
    c.controller.kind = kind;
    c.scenario.name = scenario;
    c.validate()?;
    Ok(c)
}

/// A plant's error (true or sensed) and u noise with controller `kind`, N m.
fn case_error(
    base: &Config,
    kind: ControllerKind,
    scenario: ScenarioName,
    plant: &Plant,
) -> anyhow::Result<(f64, f64)> {
    let m = run(&case_config(base, kind, scenario, plant.sets)?)?.summary.metrics;
    Ok((if plant.sensed { m.rms_error_sensed_nm } else { m.rms_error_nm }, m.u_noise_rms_nm))
}

/// A baseline's error: where the observer estimates the state (the ESO),
/// the better of feeding back that estimate and the measured state (a
/// sensing improvement is the baselines' too, if it helps them).
fn baseline_error(base: &Config, kind: ControllerKind, scenario: ScenarioName, plant: &Plant) -> anyhow::Result<f64> {
    let estimate = case_error(base, kind, scenario, plant)?.0;
    if base.observer.kind == ObserverKind::Dob || base.controller.feedback_state == FeedbackState::Measured {
        return Ok(estimate);
    }
    let mut measured = base.clone();
    measured.controller.feedback_state = FeedbackState::Measured;
    Ok(estimate.min(case_error(&measured, kind, scenario, plant)?.0))
}

/// Run every case on `base`.
pub fn scorecard(base: &Config) -> anyhow::Result<Scorecard> {
    let mut cases = Vec::new();
    let mut u_noise_nm = f64::NAN;
    for scenario in [ScenarioName::Sine5Hz, ScenarioName::Steps] {
        for plant in &PLANTS {
            let (dfdob_nm, u_noise) = case_error(base, ControllerKind::Dfdob, scenario, plant)?;
            if scenario == ScenarioName::Sine5Hz && plant.sets.is_empty() {
                u_noise_nm = u_noise;
            }
            let baselines_nm: Vec<(String, f64)> = BASELINES
                .iter()
                .map(|&k| Ok((k.name().to_string(), baseline_error(base, k, scenario, plant)?)))
                .collect::<anyhow::Result<_>>()?;
            let (best, best_nm) =
                baselines_nm.iter().cloned().fold((String::new(), f64::INFINITY), |m, b| if b.1 < m.1 { b } else { m });
            let ratio = best_nm / dfdob_nm;
            let target_ratio = if plant.sets.is_empty() { 1.0 / NOMINAL_WITHIN } else { PERTURBED_FACTOR };
            cases.push(Case {
                plant: plant.name.into(),
                scenario: scenario.name().into(),
                error: if plant.sensed { "sensed" } else { "true" }.into(),
                dfdob_nm,
                baselines_nm,
                best,
                ratio,
                target_ratio,
                met: ratio >= target_ratio,
            });
        }
    }
    // Today's u noise: the seed's DOb at the reference g.
    let reference =
        base.with_sets(&[format!("observer.bandwidth_rad_s={REFERENCE_G:?}"), "observer.kind=\"dob\"".to_string()])?;
    let u_noise_reference_nm = run(&case_config(&reference, ControllerKind::Dfdob, ScenarioName::Sine5Hz, &[])?)?
        .summary
        .metrics
        .u_noise_rms_nm;
    let met = cases.iter().all(|c| c.met) && u_noise_nm <= u_noise_reference_nm * (1.0 + 1e-9);
    let observer = base.observer.kind.name().to_string();
    Ok(Scorecard { g_rad_s: base.observer.bandwidth_rad_s, observer, cases, u_noise_nm, u_noise_reference_nm, met })
}

/// `quality.md`: the scorecard as a table, errors in mN m.
pub fn markdown(s: &Scorecard) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Control quality: DF+DOb ({} observer, g = {} rad/s) against the tuned baselines\n\n\
         Generated by `sea experiment quality`. RMS force error in mN m; ratio = best baseline / DF+DOb \
         (above 1: DF+DOb is better).\n",
        s.observer, s.g_rad_s
    );
    let _ = writeln!(md, "| plant | scenario | error | DF+DOb | PID | cascade | vdob | ratio | target | met |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for c in &s.cases {
        let b: Vec<String> = c.baselines_nm.iter().map(|(_, v)| format!("{:.4}", v * 1e3)).collect();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.4} | {} | {:.2} | >= {:.2} | {} |",
            c.plant,
            c.scenario,
            c.error,
            c.dfdob_nm * 1e3,
            b.join(" | "),
            c.ratio,
            c.target_ratio,
            if c.met { "yes" } else { "no" }
        );
    }
    let _ = writeln!(
        md,
        "\nu noise of DF+DOb on the nominal 5 Hz sine: {:.3} mN m (the seed's DOb at g = {REFERENCE_G} rad/s: {:.3} mN m; \
         the goal: no higher). All goals met: {}.",
        s.u_noise_nm * 1e3,
        s.u_noise_reference_nm * 1e3,
        if s.met { "yes" } else { "no" }
    );
    md
}
