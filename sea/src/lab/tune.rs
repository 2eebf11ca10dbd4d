//! `sea tune`: the documented, repeatable tuning of the baselines.
//!
//! Procedure (the same for every baseline): on the default (nominal) plant
//! with its sensing, run the regulation steps and the 5 Hz sine for each
//! candidate gain set; the objective is the sum of the two RMS force errors,
//! each relative to the RMS of its reference. A candidate is admissible only
//! if both runs are stable and its control noise (RMS of the 100 Hz high-pass
//! of u) stays within that of the proposed controller at g = 1000 rad/s on
//! the same run — the baselines may be as noisy as the most aggressive DOb,
//! not more. Search: a log-spaced coarse grid over wide ranges, then two
//! refinements around the best point. Deterministic (seeded noise, fixed grid).

use std::fmt::Write as _;

use sea_core::config::{CascadeGains, ControllerKind, PidGains, ScenarioName, VdobGains};
use sea_core::Config;

use crate::sim::run::run;

/// Result of tuning one baseline.
#[derive(Debug, Clone)]
pub struct Tuned {
    /// Which baseline.
    pub kind: ControllerKind,
    /// Gains, in the order of [`param_names`].
    pub params: Vec<f64>,
    /// Objective at the gains (sum of relative RMS errors).
    pub objective: f64,
    /// Candidates evaluated.
    pub evaluated: usize,
}

/// Parameter names of a baseline (its config keys under `controller.<kind>`).
pub fn param_names(kind: ControllerKind) -> &'static [&'static str] {
    match kind {
        ControllerKind::Pid => &["kp", "ki_per_s", "kd_s"],
        ControllerKind::Cascade => {
            &["force_kp_rad_per_nms", "force_ki_rad_per_nms2", "velocity_kp_nms_per_rad", "velocity_ki_nm_per_rad"]
        }
        ControllerKind::Vdob => {
            &["force_kp_rad_per_nms", "force_ki_rad_per_nms2", "velocity_bandwidth_rad_s", "dob_bandwidth_rad_s"]
        }
        ControllerKind::Dfdob | ControllerKind::Excite => &[],
    }
}

/// Search ranges (low, high) of each parameter, log-spaced.
fn ranges(kind: ControllerKind) -> Vec<(f64, f64)> {
    match kind {
        ControllerKind::Pid => vec![(0.05, 50.0), (1.0, 1e4), (1e-5, 1e-1)],
        ControllerKind::Cascade => vec![(10.0, 3e4), (1e2, 3e7), (1e-5, 3e-2), (1e-4, 30.0)],
        ControllerKind::Vdob => vec![(10.0, 3e4), (1e2, 3e7), (20.0, 1999.0), (20.0, 1999.0)],
        ControllerKind::Dfdob | ControllerKind::Excite => vec![],
    }
}

/// `config` with the baseline `kind` selected and its gains set to `p`.
pub fn with_gains(config: &Config, kind: ControllerKind, p: &[f64]) -> Config {
    let mut c = config.clone();
    c.controller.kind = kind;
    match kind {
        ControllerKind::Pid => {
            c.controller.pid = PidGains { kp: p[0], ki_per_s: p[1], kd_s: p[2], ..c.controller.pid };
        }
        ControllerKind::Cascade => {
            c.controller.cascade = CascadeGains {
                force_kp_rad_per_nms: p[0],
                force_ki_rad_per_nms2: p[1],
                velocity_kp_nms_per_rad: p[2],
                velocity_ki_nm_per_rad: p[3],
            };
        }
        ControllerKind::Vdob => {
            c.controller.vdob = VdobGains {
                force_kp_rad_per_nms: p[0],
                force_ki_rad_per_nms2: p[1],
                velocity_bandwidth_rad_s: p[2],
                dob_bandwidth_rad_s: p[3],
            };
        }
        ControllerKind::Dfdob | ControllerKind::Excite => {}
    }
    c
}

/// The two tuning runs of a config.
fn tuning_configs(base: &Config) -> [Config; 2] {
    let mut steps = base.clone();
    steps.scenario.name = ScenarioName::Steps;
    let mut sine = base.clone();
    sine.scenario.name = ScenarioName::Sine5Hz;
    [steps, sine]
}

/// Objective of one config, or None if inadmissible.
fn objective(configs: &[Config; 2], noise_budget: &[f64; 2]) -> Option<f64> {
    let mut j = 0.0;
    for (c, budget) in configs.iter().zip(noise_budget) {
        let r = run(c).ok()?;
        let m = &r.summary.metrics;
        if !m.stable || m.u_noise_rms_nm > *budget {
            return None;
        }
        j += m.rms_error_nm / m.rms_reference_nm;
    }
    Some(j)
}

/// Noise budget: the DF+DOb controller's u noise at g = 1000 rad/s on the two runs.
pub fn noise_budget(base: &Config) -> anyhow::Result<[f64; 2]> {
    let mut c = base.clone();
    c.controller.kind = ControllerKind::Dfdob;
    c.observer.bandwidth_rad_s = 1000.0;
    let [a, b] = tuning_configs(&c);
    Ok([run(&a)?.summary.metrics.u_noise_rms_nm, run(&b)?.summary.metrics.u_noise_rms_nm])
}

fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n).map(|i| (lo.ln() + (hi.ln() - lo.ln()) * i as f64 / (n - 1) as f64).exp()).collect()
}

fn cartesian(axes: &[Vec<f64>]) -> Vec<Vec<f64>> {
    axes.iter().fold(vec![Vec::new()], |acc, axis| {
        acc.iter().flat_map(|prefix| axis.iter().map(move |&v| [prefix.as_slice(), &[v]].concat())).collect()
    })
}

/// Evaluate candidates on all cores; returns (objective, params) of the best.
fn best_of(
    base: &Config,
    kind: ControllerKind,
    candidates: Vec<Vec<f64>>,
    budget: &[f64; 2],
) -> Option<(f64, Vec<f64>)> {
    let workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let chunk = candidates.len().div_ceil(workers).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = candidates
            .chunks(chunk)
            .map(|part| {
                s.spawn(move || {
                    part.iter()
                        .filter_map(|p| {
                            let configs = tuning_configs(&with_gains(base, kind, p));
                            objective(&configs, budget).map(|j| (j, p.clone()))
                        })
                        .min_by(|a, b| a.0.total_cmp(&b.0))
                })
            })
            .collect();
        handles.into_iter().filter_map(|h| h.join().ok().flatten()).min_by(|a, b| a.0.total_cmp(&b.0))
    })
}

/// Tune one baseline from `base` (normally the built-in default config).
pub fn tune(base: &Config, kind: ControllerKind, coarse_points: usize) -> anyhow::Result<Tuned> {
    let budget = noise_budget(base)?;
    let r = ranges(kind);
    let axes: Vec<Vec<f64>> = r.iter().map(|&(lo, hi)| log_grid(lo, hi, coarse_points)).collect();
    let mut evaluated = 0;
    let candidates = cartesian(&axes);
    evaluated += candidates.len();
    let (mut j, mut best) = best_of(base, kind, candidates, &budget)
        .ok_or_else(|| anyhow::anyhow!("no admissible {} gains in the grid", kind.name()))?;
    // Two refinements: 5 points per axis around the best, shrinking the span.
    let mut span: Vec<f64> = r.iter().map(|&(lo, hi)| (hi / lo).powf(1.0 / (coarse_points - 1) as f64)).collect();
    for _ in 0..2 {
        let axes: Vec<Vec<f64>> = best
            .iter()
            .zip(&span)
            .zip(&r)
            .map(|((&b, &s), &(lo, hi))| log_grid((b / s).max(lo * 0.5), (b * s).min(hi * 2.0), 5))
            .collect();
        let candidates = cartesian(&axes);
        evaluated += candidates.len();
        if let Some((jn, bn)) = best_of(base, kind, candidates, &budget) {
            if jn < j {
                j = jn;
                best = bn;
            }
        }
        span = span.iter().map(|s| s.sqrt()).collect();
    }
    Ok(Tuned { kind, params: best, objective: j, evaluated })
}

/// The text of config/baselines.toml for the tuned gains.
pub fn baselines_toml(base: &Config, tuned: &[Tuned]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Gains of the baseline controllers, generated by `sea tune --write config/baselines.toml`.");
    let _ = writeln!(s, "# Procedure: sea/src/tune.rs (objective: relative RMS force error on steps + 5 Hz sine,");
    let _ =
        writeln!(s, "# control noise capped at the DF+DOb controller's at g = 1000 rad/s; nominal plant and sensing).");
    for t in tuned {
        let _ = writeln!(s, "\n# objective {:.4} ({} candidates)", t.objective, t.evaluated);
        let _ = writeln!(s, "[controller.{}]", t.kind.name());
        for (name, v) in param_names(t.kind).iter().zip(&t.params) {
            let _ = writeln!(s, "{name} = {v:e}");
        }
        if t.kind == ControllerKind::Pid {
            let _ = writeln!(s, "derivative_filter_hz = {:?}", base.controller.pid.derivative_filter_hz);
        }
    }
    s
}
