//! `sea identify` from config to files: the excitation run (the `excite`
//! controller on a multisine, the supervisor active), its whole periods,
//! the fit ([`crate::lab::identify`]) and `identified.toml`, `summary.json`,
//! `fit.png`.

use std::path::Path;

use anyhow::Context;
use sea_core::config::{ControllerKind, DriveBackend, EnvironmentKind, ScenarioName};
use sea_core::scenario::{Multisine, Scenario};
use sea_core::{Config, NominalModel};
use serde_json::json;

use crate::lab::identify::{estimate, fit, peaks_per_nm, Fit, Frf, Link};
use crate::sim::harness::Sample;
use crate::sim::plots::{bode_chart, colors, Series};
use crate::stack::recorded_run::{trace_of, Runner};

/// How `sea identify` excites and what it assumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifyOptions {
    /// The link's situation the fit assumes.
    pub link: Link,
    /// Peak of the multisine, N m (None: the safe default, [`Excitation::amplitude_nm`]).
    pub amplitude_nm: Option<f64>,
    /// Constant torque the multisine rides on, N m (contact: presses the link into the environment).
    pub offset_nm: f64,
    /// Periods analysed (one more runs first, to settle).
    pub periods: u32,
    /// Where the excitation runs.
    pub runner: Runner,
}

/// Share of each configured limit the default excitation may reach
/// (on the nominal model: the true one may differ).
pub const LIMIT_SHARE: f64 = 0.5;
/// Share of the smallest torque limit the default multisine's peak may reach.
pub const TORQUE_SHARE: f64 = 0.25;

/// Share of the offset the default multisine's peak may reach in contact
/// (more, and the link lifts off the environment at its low tones).
pub const CONTACT_SHARE: f64 = 0.5;

/// The excitation run's config and why its amplitude is what it is.
#[derive(Debug, Clone)]
pub struct Excitation {
    /// The config that runs (controller `excite`, scenario `multisine`).
    pub config: Config,
    /// Peak of the multisine, N m.
    pub amplitude_nm: f64,
    /// What bounds a default amplitude (or "--amplitude").
    pub bound_by: &'static str,
    /// The multisine.
    pub multisine: Multisine,
    /// First cycle of the analysed periods.
    pub first_cycle: u64,
    /// Samples per period.
    pub period_samples: usize,
}

/// The smallest of the torque limits that apply to the command, N m.
fn torque_limit_nm(c: &Config) -> f64 {
    c.supervisor.torque_max_nm.min(c.drive.torque_limit_nm).min(c.controller.u_max_nm)
}

/// A refused option or configuration, with what to do instead.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

/// The excitation for `base` and `o`: checks the assumption against a
/// simulated environment, and sizes the default amplitude so that on the
/// nominal model the spring deflection and link speed stay within
/// [`LIMIT_SHARE`] of the supervisor's limits and the peak torque within
/// [`TORQUE_SHARE`] of the smallest torque limit.
pub fn excitation(base: &Config, o: &IdentifyOptions) -> anyhow::Result<Excitation> {
    if base.drive.backend == DriveBackend::Sim {
        let env = base.plant.environment.kind;
        match (o.link, env) {
            (Link::Free, EnvironmentKind::Free) | (Link::Contact, EnvironmentKind::SpongeMetal) => {}
            (Link::Free, _) => {
                return Err(Refused(format!(
                    "--link free assumes nothing touches the link, but the simulated plant's environment \
                     (plant.environment.kind = \"{}\") touches it at rest: use --link contact, or \
                     --set plant.environment.kind='\"free\"'",
                    env.name()
                ))
                .into())
            }
            (Link::Contact, _) => {
                return Err(Refused(
                    "--link contact needs an environment, but the simulated plant has none \
                     (plant.environment.kind = \"free\"): use --link free"
                        .into(),
                )
                .into())
            }
        }
    }
    if o.link == Link::Contact && o.offset_nm <= 0.0 {
        return Err(Refused(format!(
            "--link contact needs an --offset > 0 N m that presses the link into the environment (got {})",
            o.offset_nm
        ))
        .into());
    }
    if o.periods < 2 {
        return Err(
            Refused(format!("--periods {}: at least 2 (the spread of the periods is the noise)", o.periods)).into()
        );
    }
    let mut c = base.clone();
    c.controller.kind = ControllerKind::Excite;
    c.scenario.name = ScenarioName::Multisine;
    c.scenario.offset_nm = o.offset_nm;
    c.scenario.amplitude_nm = 1.0;
    let Scenario::Multisine(unit) = Scenario::from_config(&c.scenario) else {
        unreachable!("the multisine scenario builds a multisine")
    };
    let limit = torque_limit_nm(base);
    let (amplitude_nm, bound_by) = match o.amplitude_nm {
        Some(a) => {
            if !(a.is_finite() && a > 0.0 && o.offset_nm.abs() + a <= limit) {
                return Err(Refused(format!(
                    "--amplitude {a}: must be > 0 with |offset| + amplitude <= {limit} N m (the smallest torque limit)"
                ))
                .into());
            }
            (a, "--amplitude")
        }
        None => {
            let (deflection, speed) = peaks_per_nm(&unit, &base.nominal);
            let contact = if o.link == Link::Contact { CONTACT_SHARE * o.offset_nm } else { f64::INFINITY };
            let candidates = [
                (TORQUE_SHARE * limit - o.offset_nm.abs(), "the torque limits"),
                (contact, "--offset (the contact must hold)"),
                (LIMIT_SHARE * base.supervisor.deflection_max_rad / deflection, "supervisor.deflection_max_rad"),
                (LIMIT_SHARE * base.supervisor.link_speed_max_rad_s / speed, "supervisor.link_speed_max_rad_s"),
            ];
            let (a, by) = candidates.into_iter().fold((f64::INFINITY, ""), |m, c| if c.0 < m.0 { c } else { m });
            if a.is_nan() || a <= 0.0 {
                return Err(Refused(format!(
                    "--offset {} leaves no room for an excitation within {TORQUE_SHARE} of the torque limit {limit} N m",
                    o.offset_nm
                ))
                .into());
            }
            (a, by)
        }
    };
    c.scenario.amplitude_nm = amplitude_nm;
    let period_s = c.scenario.multisine_period_s;
    let settle_s = c.scenario.onset_s + period_s;
    c.scenario.duration_s = settle_s + f64::from(o.periods) * period_s + 2.0 * c.timing.sample_period_s;
    c.validate()?;
    let multisine = Multisine { amplitude_nm, ..unit };
    let t = c.timing.sample_period_s;
    Ok(Excitation {
        first_cycle: (settle_s / t).round() as u64,
        period_samples: (period_s / t).round() as usize,
        config: c,
        amplitude_nm,
        bound_by,
        multisine,
    })
}

/// The whole periods of `samples` after the settling one: `[u, q1, q2]`
/// (applied torque, measured angles) per sample. A period with a cycle
/// missing from the record is left out; a trip is an error.
pub fn periods(samples: &[Sample], e: &Excitation) -> anyhow::Result<(Vec<Vec<[f64; 3]>>, usize)> {
    let t = e.config.timing.sample_period_s;
    let by_cycle: std::collections::BTreeMap<u64, &Sample> =
        samples.iter().map(|s| ((s.t_s / t).round() as u64, s)).collect();
    if let Some(s) = samples.iter().find(|s| s.tripped) {
        anyhow::bail!("the supervisor tripped at t = {:.3} s: a smaller --amplitude stays within the limits", s.t_s);
    }
    let last = by_cycle.keys().next_back().copied().unwrap_or(0);
    let n = e.period_samples as u64;
    let mut out = Vec::new();
    let mut skipped = 0;
    let mut start = e.first_cycle;
    while start + n <= last + 1 {
        let period: Option<Vec<[f64; 3]>> =
            (start..start + n).map(|k| by_cycle.get(&k).map(|s| [s.u_nm, s.q1_meas_rad, s.q2_meas_rad])).collect();
        match period {
            Some(p) => out.push(p),
            None => skipped += 1,
        }
        start += n;
    }
    Ok((out, skipped))
}

/// Everything one identification produced.
#[derive(Debug, Clone)]
pub struct Identified {
    /// The excitation that ran.
    pub excitation: Excitation,
    /// The measured responses.
    pub frf: Frf,
    /// The fit.
    pub fit: Fit,
    /// Periods left out because the record missed cycles in them.
    pub skipped_periods: usize,
}

/// Run the excitation and fit the model.
pub fn identify(base: &Config, o: &IdentifyOptions) -> anyhow::Result<Identified> {
    let excitation = excitation(base, o)?;
    let samples = trace_of(&excitation.config, o.runner).context("the excitation run")?;
    let (periods, skipped_periods) = periods(&samples, &excitation)?;
    let harmonics: Vec<u32> = excitation.multisine.tones.iter().map(|t| t.harmonic).collect();
    let t = excitation.config.timing.sample_period_s;
    let frf = estimate(&periods, &harmonics, t)?;
    let fit = fit(&frf, o.link, t, &base.nominal)?;
    Ok(Identified { excitation, frf, fit, skipped_periods })
}

/// `identified.toml`: the `[nominal]` table, with how it was found as comments.
pub fn nominal_toml(id: &Identified) -> String {
    let m = id.fit.nominal;
    let e = &id.excitation;
    let mut s = format!(
        "# Identified by `sea identify`: {} periods of a {}-tone multisine, {}-{} Hz, peak {:.3} mN m.\n\
         # Assumption: {}.\n\
         # Fit: q1/u {:.2} %, q2/u {:.2} %, chi2/dof {:.2}. Use with --config <this file>.\n",
        id.frf.periods,
        e.multisine.tones.len(),
        id.frf.freq_hz.first().copied().unwrap_or(0.0),
        id.frf.freq_hz.last().copied().unwrap_or(0.0),
        e.amplitude_nm * 1e3,
        id.fit.link.assumption(),
        id.fit.fit_percent[0],
        id.fit.fit_percent[1],
        id.fit.chi2_per_dof,
    );
    if id.fit.link == Link::Contact {
        for extra in id.fit.estimates.iter().skip(4) {
            s.push_str(&format!("# {} = {:e} (not part of [nominal])\n", extra.name, extra.value));
        }
        s.push_str(
            "# b2 is the starting [nominal]'s: in contact only b2 + b_e is determined (--link free finds b2).\n",
        );
    }
    // The table through the config's own schema, so its keys are the ones `--config` reads.
    #[derive(serde::Serialize)]
    struct Table {
        nominal: NominalModel,
    }
    match toml::to_string(&Table { nominal: m }) {
        Ok(table) => s.push_str(&table),
        Err(e) => unreachable!("a [nominal] of floats always serialises: {e}"),
    }
    s
}

/// The simulated plant's true parameters in [`Link::names`] order (sim
/// backend only; in contact, the sponge's).
fn truth(c: &Config, link: Link) -> Option<Vec<f64>> {
    (c.drive.backend == DriveBackend::Sim).then(|| {
        let m: &NominalModel = &c.plant.model;
        let e = &c.plant.environment;
        let mut t = vec![m.m1_kgm2, m.b1_nms_per_rad, m.k_nm_per_rad, m.m2_kgm2, m.b2_nms_per_rad];
        if link == Link::Contact {
            t[4] += e.sponge_damping_nms_per_rad;
            t.push(e.sponge_stiffness_nm_per_rad);
        }
        t
    })
}

/// `summary.json`: every value with its uncertainty, the fit quality, the
/// excitation, and on the sim backend the true values and the errors.
pub fn summary(id: &Identified, base: &Config) -> serde_json::Value {
    let truth = truth(base, id.fit.link);
    let params: Vec<serde_json::Value> = id
        .fit
        .estimates
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let mut v = json!({ "name": e.name, "value": e.value, "std": e.std, "rel_std_percent": e.rel_std_percent });
            if let Some(t) = truth.as_ref().map(|t| t[i]) {
                v["sim_truth"] = json!(t);
                v["error_percent"] = json!(100.0 * (e.value / t - 1.0));
            }
            v
        })
        .collect();
    let e = &id.excitation;
    json!({
        "link": id.fit.link,
        "assumption": id.fit.link.assumption(),
        "friction_note": "viscous friction only: Coulomb friction on the motor acts as extra damping at the \
                          excitation's amplitude and biases b1 (and, less, m1 and k); m2 and b2 come from the \
                          link equation, which it does not enter",
        "parameters": params,
        "nominal": id.fit.nominal,
        "fit": {
            "chi2_per_dof": id.fit.chi2_per_dof,
            "fit_percent_q1_over_u": id.fit.fit_percent[0],
            "fit_percent_q2_over_u": id.fit.fit_percent[1],
            "iterations": id.fit.iterations,
        },
        "excitation": {
            "tones": e.multisine.tones.len(),
            "from_hz": id.frf.freq_hz.first(),
            "to_hz": id.frf.freq_hz.last(),
            "period_s": e.multisine.period_s,
            "peak_nm": e.amplitude_nm,
            "offset_nm": e.multisine.offset_nm,
            "amplitude_bound_by": e.bound_by,
            "periods_analysed": id.frf.periods,
            "periods_skipped": id.skipped_periods,
        },
    })
}

/// `fit.png`: measured against fitted |Q1/U|, |Q2/U| (dB re 1 rad/(N m)) and phase.
pub fn plot(path: &Path, id: &Identified) -> anyhow::Result<()> {
    let f = &id.frf.freq_hz;
    let db = |h: &nalgebra::Complex<f64>| 20.0 * h.norm().log10();
    let deg = |hs: &[nalgebra::Complex<f64>]| -> Vec<f64> {
        let mut last: Option<f64> = None;
        hs.iter()
            .map(|h| {
                let mut p = h.arg();
                if let Some(l) = last {
                    p += 2.0 * std::f64::consts::PI * ((l - p) / (2.0 * std::f64::consts::PI)).round();
                }
                last = Some(p);
                p.to_degrees()
            })
            .collect()
    };
    let fit1: Vec<_> = id.fit.fitted.iter().map(|h| h.0).collect();
    let fit2: Vec<_> = id.fit.fitted.iter().map(|h| h.1).collect();
    let curves: [(&str, &[nalgebra::Complex<f64>], plotters::style::RGBColor); 4] = [
        ("q1/u measured", &id.frf.h1, colors::A),
        ("q1/u fit", &fit1, colors::REFERENCE),
        ("q2/u measured", &id.frf.h2, colors::B),
        ("q2/u fit", &fit2, colors::C),
    ];
    let series = |value: &dyn Fn(&[nalgebra::Complex<f64>]) -> Vec<f64>| -> Vec<Series> {
        curves
            .iter()
            .map(|(label, h, color)| Series { label, points: f.iter().copied().zip(value(h)).collect(), color: *color })
            .collect()
    };
    let mag = series(&|h| h.iter().map(db).collect());
    let phase = series(&|h| deg(h));
    let title = format!(
        "sea identify: measured and fitted responses (link {}, fit {:.1} % / {:.1} %)",
        match id.fit.link {
            Link::Free => "free",
            Link::Contact => "in contact",
        },
        id.fit.fit_percent[0],
        id.fit.fit_percent[1]
    );
    bode_chart(path, &title, &mag, &phase)
}

/// Write `identified.toml`, `summary.json` and `fit.png` to `dir`.
pub fn write(dir: &Path, id: &Identified, base: &Config) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    std::fs::write(dir.join("identified.toml"), nominal_toml(id))?;
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary(id, base))?)?;
    plot(&dir.join("fit.png"), id)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The issue's plant: m2 +40 %, k -15 %, b1 and b2 doubled, default sensing (16-bit encoders, noise).
    const PERTURBED: [&str; 4] = [
        "plant.model.m2_kgm2=5.6e-6",
        "plant.model.k_nm_per_rad=0.119",
        "plant.model.b1_nms_per_rad=2.36e-4",
        "plant.model.b2_nms_per_rad=1.97e-4",
    ];

    fn config(sets: &[&str]) -> Config {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Config::load(None, &sets).unwrap()
    }

    fn options(link: Link, offset_nm: f64) -> IdentifyOptions {
        IdentifyOptions { link, amplitude_nm: None, offset_nm, periods: 10, runner: Runner::InProcess }
    }

    /// Relative errors of the fitted parameters against the plant's truth.
    fn errors(id: &Identified, c: &Config) -> Vec<(&'static str, f64)> {
        let t = truth(c, id.fit.link).unwrap();
        id.fit.estimates.iter().zip(t).map(|(e, t)| (e.name, e.value / t - 1.0)).collect()
    }

    fn within(errors: &[(&str, f64)], name: &str, bound: f64) {
        let e = errors.iter().find(|(n, _)| *n == name).unwrap().1;
        assert!(e.abs() <= bound, "{name}: error {:.2} % > {:.0} % ({errors:?})", 100.0 * e, 100.0 * bound);
    }

    /// The issue's bounds: m1, m2 and k within 3 %, b1 and b2 within 20 %.
    fn within_the_issue_bounds(errors: &[(&str, f64)]) {
        for name in ["m1_kgm2", "m2_kgm2", "k_nm_per_rad"] {
            within(errors, name, 0.03);
        }
        for name in ["b1_nms_per_rad", "b2_nms_per_rad"] {
            within(errors, name, 0.20);
        }
    }

    #[test]
    fn the_perturbed_plant_comes_out_within_3_and_20_percent() {
        let c = config(&[&PERTURBED[..], &["plant.environment.kind=\"free\""]].concat());
        let id = identify(&c, &options(Link::Free, 0.0)).unwrap();
        let e = errors(&id, &c);
        within_the_issue_bounds(&e);
        assert!(id.fit.fit_percent.iter().all(|&f| f > 95.0), "{:?}", id.fit.fit_percent);
        // The reported uncertainty covers the error (3 sigma, or 0.5 % for what noise alone cannot show).
        for (est, (_, err)) in id.fit.estimates.iter().zip(&e) {
            assert!(
                err.abs() * 100.0 <= (3.0 * est.rel_std_percent).max(0.5),
                "{}: {err} vs {}",
                est.name,
                est.rel_std_percent
            );
        }
    }

    #[test]
    fn a_wrong_nominal_model_only_moves_the_start() {
        let wrong = [
            "nominal.m1_kgm2=6e-6",
            "nominal.m2_kgm2=1.5e-6",
            "nominal.k_nm_per_rad=0.3",
            "nominal.b1_nms_per_rad=1e-5",
            "nominal.b2_nms_per_rad=5e-4",
        ];
        let c = config(&[&PERTURBED[..], &wrong[..], &["plant.environment.kind=\"free\""]].concat());
        let id = identify(&c, &options(Link::Free, 0.0)).unwrap();
        let e = errors(&id, &c);
        within_the_issue_bounds(&e);
    }

    /// Coulomb friction (0.5 mN m, breakaway 0.8) acts as damping at the
    /// excitation's amplitude: b1 comes out high; m1, m2 and k within 10 %.
    #[test]
    fn coulomb_friction_biases_b1_and_leaves_the_inertias_and_k_within_10_percent() {
        let friction = ["plant.coulomb_nm=0.0005", "plant.breakaway_nm=0.0008"];
        let c = config(&[&PERTURBED[..], &friction[..], &["plant.environment.kind=\"free\""]].concat());
        let id = identify(&c, &options(Link::Free, 0.0)).unwrap();
        let e = errors(&id, &c);
        for name in ["m1_kgm2", "m2_kgm2", "k_nm_per_rad"] {
            within(&e, name, 0.10);
        }
        let b1 = e.iter().find(|(n, _)| *n == "b1_nms_per_rad").unwrap().1;
        assert!(b1 > 0.5, "Coulomb friction shows as extra motor damping: b1 error {b1}");
    }

    #[test]
    fn in_contact_the_motor_side_and_the_environment_come_out() {
        let c = config(&PERTURBED);
        let id = identify(&c, &options(Link::Contact, 0.002)).unwrap();
        let e = errors(&id, &c);
        for name in ["m1_kgm2", "m2_kgm2", "k_nm_per_rad", "environment_k_nm_per_rad"] {
            within(&e, name, 0.03);
        }
        within(&e, "b2_plus_environment_b_nms_per_rad", 0.20);
        within(&e, "b1_nms_per_rad", 0.20);
        assert_eq!(id.fit.nominal.b2_nms_per_rad, c.nominal.b2_nms_per_rad, "b2 alone is not determined in contact");
    }

    #[test]
    fn the_default_excitation_stays_within_its_share_of_the_limits() {
        let c = config(&["plant.environment.kind=\"free\""]);
        let e = excitation(&c, &options(Link::Free, 0.0)).unwrap();
        let trace = trace_of(&e.config, Runner::InProcess).unwrap();
        let limit = torque_limit_nm(&c);
        let s = &c.supervisor;
        let max = |f: fn(&Sample) -> f64| trace.iter().map(f).fold(0.0, |m: f64, v| m.max(v.abs()));
        // The centring PD adds a little to the multisine's peak.
        assert!(max(|s| s.u_nm) <= 1.05 * TORQUE_SHARE * limit, "u {}", max(|s| s.u_nm));
        assert!(max(|s| s.q1_rad - s.q2_rad) <= LIMIT_SHARE * s.deflection_max_rad);
        assert!(max(|s| s.dq2_rad_s) <= LIMIT_SHARE * s.link_speed_max_rad_s);
        // A smaller supervisor limit makes a smaller default amplitude.
        let tight = config(&["plant.environment.kind=\"free\"", "supervisor.deflection_max_rad=0.01"]);
        let e2 = excitation(&tight, &options(Link::Free, 0.0)).unwrap();
        assert!(e2.amplitude_nm < e.amplitude_nm && e2.bound_by == "supervisor.deflection_max_rad");
    }

    #[test]
    fn assumptions_that_contradict_the_simulated_environment_are_refused() {
        let contact_env = config(&[]);
        let err = excitation(&contact_env, &options(Link::Free, 0.0)).unwrap_err();
        assert!(err.to_string().contains("--link contact"), "{err}");
        let free_env = config(&["plant.environment.kind=\"free\""]);
        let err = excitation(&free_env, &options(Link::Contact, 0.002)).unwrap_err();
        assert!(err.to_string().contains("--link free"), "{err}");
        let err = excitation(&contact_env, &options(Link::Contact, 0.0)).unwrap_err();
        assert!(err.to_string().contains("--offset"), "{err}");
        let too_big = IdentifyOptions { amplitude_nm: Some(0.05), ..options(Link::Contact, 0.002) };
        assert!(excitation(&contact_env, &too_big).unwrap_err().to_string().contains("torque limit"));
    }

    #[test]
    fn a_period_with_a_cycle_missing_is_left_out_and_a_trip_refused() {
        let c = config(&["plant.environment.kind=\"free\""]);
        let o = IdentifyOptions { periods: 4, ..options(Link::Free, 0.0) };
        let e = excitation(&c, &o).unwrap();
        let mut trace = trace_of(&e.config, Runner::InProcess).unwrap();
        let (all, skipped) = periods(&trace, &e).unwrap();
        assert_eq!((all.len(), skipped), (4, 0));
        // A cycle of the third period lost (as a realtime record may): that period goes, the rest stay.
        let lost = e.first_cycle as usize + 2 * e.period_samples + 17;
        let kept = trace.remove(lost);
        let (some, skipped) = periods(&trace, &e).unwrap();
        assert_eq!((some.len(), skipped), (3, 1));
        assert_eq!((some[0].clone(), some[2].clone()), (all[0].clone(), all[3].clone()));
        trace.insert(lost, Sample { tripped: true, ..kept });
        assert!(periods(&trace, &e).unwrap_err().to_string().contains("tripped"));
    }

    #[test]
    fn identified_toml_is_a_config_file() {
        let c = config(&["plant.environment.kind=\"free\""]);
        let id = identify(&c, &IdentifyOptions { periods: 3, ..options(Link::Free, 0.0) }).unwrap();
        let loaded = Config::load(Some(&nominal_toml(&id)), &[]).unwrap();
        assert_eq!(loaded.nominal, id.fit.nominal);
    }
}
