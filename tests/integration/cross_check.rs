//! Cross-checks against independent formulations.
//!
//! - Gains and the observer against `tests/data/reference.json`, written by
//!   `tools/reference.py` (exact rational coefficient matching with sympy; the
//!   unscaled 12-state z-form observer discretised with scipy's expm).
//! - The differential-flatness references against a forward simulation of
//!   the plant equations of docs/design/control.md section 1 driven by the continuous u_ref(t).

use observer::DisturbanceObserver;
use sea_core::config::{ObserverConfig, StateHold};
use sea_core::{Config, NominalModel, State};

use crate::support::shared;

fn reference() -> serde_json::Value {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/reference.json"))
        .expect("reference.json");
    serde_json::from_str(&text).expect("valid JSON")
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

#[test]
fn gains_match_exact_coefficient_matching() {
    let _g = shared();
    let r = reference();
    let model = NominalModel::default();
    for case in r["gains"].as_array().unwrap() {
        let poles = floats(&case["poles"]);
        let want = floats(&case["k"]);
        let k = sea_core::poles::continuous_gains(&model, &[poles[0], poles[1], poles[2], poles[3]]).unwrap();
        for i in 0..4 {
            assert!((k[i] - want[i]).abs() <= 1e-9 * want[i].abs(), "poles {poles:?} k{i}: {} vs {}", k[i], want[i]);
        }
    }
}

#[test]
fn observer_matches_the_unscaled_z_form_discretised_by_scipy() {
    let _g = shared();
    let r = reference();
    let model = NominalModel::default();
    let t = r["sample_period_s"].as_f64().unwrap();
    let x_at = |k: usize| {
        let s = k as f64 * t;
        State {
            q1_rad: 0.01 * (7.0 * s).sin() + 0.003 * s,
            dq1_rad_s: 0.07 * (7.0 * s).cos() + 0.003,
            q2_rad: 0.004 * (5.0 * s + 0.3).sin(),
            dq2_rad_s: 0.02 * (5.0 * s + 0.3).cos(),
        }
    };
    let u_at = |k: usize| 2e-3 * (40.0 * k as f64 * t).sin() + 1e-3;
    for case in r["observer"].as_array().unwrap() {
        let g = case["g"].as_f64().unwrap();
        let cfg = ObserverConfig {
            bandwidth_rad_s: g,
            max_gt: 1.0,
            state_hold: StateHold::Foh,
            ..Config::default().observer
        };
        let mut dob = DisturbanceObserver::new(&model, t, &cfg).unwrap();
        dob.reset(&x_at(0));
        let rows = case["trace"].as_array().unwrap();
        let mut next = rows.iter().peekable();
        for k in 1..=400 {
            let est = *dob.update(&x_at(k), u_at(k - 1)).unwrap();
            if let Some(row) = next.peek() {
                if row["k"].as_u64().unwrap() as usize == k {
                    for (name, got) in [("dis", est.dis), ("dis_dot", est.dis_dot), ("dis_ddot", est.dis_ddot)] {
                        let want = floats(&row[name]);
                        let scale = want.iter().fold(1.0_f64, |a, w| a.max(w.abs()));
                        // The unscaled reference cancels L3 x ~ 1e7 against dis'' ~ 1e4,
                        // so it carries ~1e-7 relative rounding itself.
                        for ch in 0..4 {
                            assert!(
                                (got[ch] - want[ch]).abs() <= 1e-6 * scale,
                                "g {g} k {k} {name}[{ch}]: {} vs {}",
                                got[ch],
                                want[ch]
                            );
                        }
                    }
                    next.next();
                }
            }
        }
        assert!(next.peek().is_none(), "every reference row was checked");
    }
}

#[test]
fn flatness_references_drive_the_forward_model_along_the_force_goal() {
    let _g = shared();
    // Integrate the plant of docs/design/control.md section 1 (written out here, not the
    // drive-io plant) with u(t) = u_ref(t) evaluated continuously from the DF
    // map, y integrated alongside from y'' = (F - d2 - b2 y')/m2, with a known
    // constant link disturbance d2 and collocated d1 fed to both sides.
    let m = NominalModel::default();
    let (d1, d2) = (3e-4, 2e-3);
    let f = |t: f64| {
        let w = 2.0 * std::f64::consts::PI * 5.0;
        [7e-3 + 3e-3 * (w * t).sin(), 3e-3 * w * (w * t).cos(), -3e-3 * w * w * (w * t).sin()]
    };
    // Start on the reference: y = 0, y' = 0.
    let r0 = controller::DfDob::references(&m, 0.0, 0.0, f(0.0), d1, d2);
    // z = [q1, q1', q2, q2', y, y']
    let mut z = [r0.x_ref[0], r0.x_ref[1], r0.x_ref[2], r0.x_ref[3], 0.0, 0.0];
    let rhs = |t: f64, z: &[f64; 6]| {
        let r = controller::DfDob::references(&m, z[4], z[5], f(t), d1, d2);
        let spring = m.k_nm_per_rad * (z[0] - z[2]);
        [
            z[1],
            (r.u_ref_nm - spring - m.b1_nms_per_rad * z[1] - d1) / m.m1_kgm2,
            z[3],
            (spring - m.b2_nms_per_rad * z[3] - d2) / m.m2_kgm2,
            z[5],
            r.y_ddot,
        ]
    };
    let h = 1e-6;
    let mut worst = 0.0_f64;
    for i in 0..200_000 {
        let t = i as f64 * h;
        let add = |a: &[f64; 6], b: &[f64; 6], s: f64| std::array::from_fn::<f64, 6, _>(|j| a[j] + s * b[j]);
        let k1 = rhs(t, &z);
        let k2 = rhs(t + h / 2.0, &add(&z, &k1, h / 2.0));
        let k3 = rhs(t + h / 2.0, &add(&z, &k2, h / 2.0));
        let k4 = rhs(t + h, &add(&z, &k3, h));
        z = std::array::from_fn(|j| z[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]));
        let spring = m.k_nm_per_rad * (z[0] - z[2]);
        worst = worst.max((spring - f(t + h)[0]).abs());
    }
    // The force follows the goal to integration precision over 0.2 s (one period is 0.2 s).
    assert!(worst < 1e-10, "largest force deviation {worst} N m");
}
