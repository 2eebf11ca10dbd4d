//! The ESO against a finely integrated nominal plant (the DOb tests' plant),
//! and its error dynamics against the designed poles.

use nalgebra::{DMatrix, Vector4};
use sea_core::config::{ObserverConfig, ObserverKind, StateHold};
use sea_core::{NominalModel, State};

use super::{poly, ExtendedStateObserver};
use crate::dob::tests::{config, excitation, plant_step, T};
use crate::{Observer, ObserverError};

fn eso_config(g: f64, ratio: f64) -> ObserverConfig {
    ObserverConfig { kind: ObserverKind::Eso, eso_velocity_ratio: ratio, ..config(g, StateHold::Foh) }
}

/// The designed error of the disturbance estimate after a unit step of the
/// disturbance at t = 0, from the poles alone: the error chain of one joint
/// has `e_a(s) = s^2 (s^2 + c1 s + c2) / p(s)` with `p(s) = (s + r g)^2 (s + g)^3`
/// (module docs), evaluated here through a companion realisation.
fn designed_step_error(g: f64, ratio: f64, t: f64) -> f64 {
    let c = poly(&[ratio * g, ratio * g, g, g, g]);
    // Controllable canonical form of N(s)/p(s), N = s^4 + c1 s^3 + c2 s^2: impulse response C e^{At} B.
    let mut a = DMatrix::<f64>::zeros(5, 5);
    for i in 0..4 {
        a[(i, i + 1)] = 1.0;
    }
    for j in 0..5 {
        a[(4, j)] = -c[4 - j];
    }
    // N(s) = s^4 + c1 s^3 + c2 s^2 is of degree 4 < 5: C = [0, 0, c2, c1, 1].
    let cvec = [0.0, 0.0, c[1], c[0], 1.0];
    let e = (a * t).exp();
    (0..5).map(|j| cvec[j] * e[(j, 4)]).sum()
}

#[test]
fn a_step_disturbance_is_estimated_with_the_designed_dynamics() {
    let m = NominalModel::default();
    for (g, ratio) in [(300.0, 2.0), (500.0, 2.0), (1000.0, 1.5), (1000.0, 2.0)] {
        for channel in [1, 3] {
            let mut eso = ExtendedStateObserver::new(&m, T, &eso_config(g, ratio)).unwrap();
            let size = 1e-3 / [m.m1_kgm2, m.m2_kgm2][channel / 2];
            let mut dis = Vector4::zeros();
            dis[channel] = size;
            let mut x = Vector4::zeros();
            let mut worst: f64 = 0.0;
            let mut other: f64 = 0.0;
            for k in 0..((30.0 / (g * T)) as usize) {
                let t = k as f64 * T;
                plant_step(&m, &mut x, t, 0.0, &|_| dis);
                let est = *eso.update(&State::from_vector(&x), 0.0).unwrap();
                let designed = size * (1.0 - designed_step_error(g, ratio, t + T));
                worst = worst.max((est.dis[channel] - designed).abs() / size);
                other = other.max(est.dis[4 - channel].abs() / size);
            }
            // The design is continuous; the sampled observer departs from it by O(g T) (measured 0.5 % at
            // g = 300, 1.3 % at 500, 3 % at 1000 rad/s).
            assert!(worst < 0.05, "g {g}, ratio {ratio}, channel {channel}: {worst:.4} of the step off the design");
            assert!(other < 0.03, "g {g}, channel {channel}: the other joint's estimate moved {other:.4} of the step");
            let settled = eso.estimate().dis[channel] / size - 1.0;
            // What is left is the intersample bias of a plant that the step accelerates (measured 1.5e-3 at g = 1000).
            assert!(settled.abs() < 5e-3, "settles on the step: {settled:e}");
        }
    }
}

#[test]
fn the_error_dynamics_have_the_designed_poles() {
    let m = NominalModel::default();
    for (g, ratio) in [(300.0, 2.0), (1000.0, 1.5), (1500.0, 1.2)] {
        let eso = ExtendedStateObserver::new(&m, T, &eso_config(g, ratio)).unwrap();
        let mut moduli: Vec<f64> = eso.m.phi.complex_eigenvalues().iter().map(|c| c.norm()).collect();
        moduli.sort_by(f64::total_cmp);
        let (fast, slow) = ((-ratio * g * T).exp(), (-g * T).exp());
        for (i, r) in moduli.iter().enumerate() {
            // Sorted by modulus: the four at -r g first, then the six at -g.
            let want = if i < 4 { fast } else { slow };
            // Repeated poles: eigenvalues of a defective matrix move by ~eps^(1/3).
            assert!((r / want - 1.0).abs() < 1e-3, "g {g}, ratio {ratio}: pole {i} at |z| = {r}, designed {want}");
        }
        assert!((eso.error_dynamics_radius() / slow - 1.0).abs() < 1e-3);
    }
}

/// Excite the plant with a torque disturbance that varies; the observer runs alongside.
fn excited(eso: &mut Observer, x: &mut Vector4<f64>, from: usize, cycles: usize) {
    let m = NominalModel::default();
    for k in from..from + cycles {
        let t = k as f64 * T;
        let u_prev = if k == 0 { 0.0 } else { excitation(t - T) };
        eso.update(&State::from_vector(x), u_prev).unwrap();
        let u = excitation(t);
        let d = |s: f64| Vector4::new(0.0, 200.0 * (40.0 * s).sin(), 0.0, 100.0);
        plant_step(&m, x, t, u, &d);
    }
}

#[test]
fn a_bandwidth_change_is_bumpless_and_tracking_goes_on() {
    let m = NominalModel::default();
    let mut eso = Observer::new(&m, T, &eso_config(600.0, 2.0)).unwrap();
    let mut x = Vector4::zeros();
    excited(&mut eso, &mut x, 0, 400);
    let before = *eso.estimate();
    eso.set_bandwidth(1000.0).unwrap();
    let after = *eso.estimate();
    assert_eq!(eso.bandwidth_rad_s(), 1000.0);
    let scale = before.dis.norm() + before.dis_dot.norm() + before.dis_ddot.norm();
    let jump = (after.dis - before.dis).norm() + (after.dis_dot - before.dis_dot).norm();
    assert!(jump < 1e-12 * scale, "estimates kept: jump {jump}");
    let state_jump = (after.state.unwrap() - before.state.unwrap()).norm();
    assert!(state_jump < 1e-12, "state estimate kept: {state_jump}");
    excited(&mut eso, &mut x, 400, 400);
    let d1 = eso.estimate().dis[1];
    let truth = 200.0 * (40.0 * 799.0 * T).sin();
    // Within the intersample error of the angles' linear hold at this g T (a few per cent of the amplitude).
    assert!((d1 - truth).abs() < 0.03 * 200.0, "still tracks: {d1} vs {truth}");
    assert!((eso.estimate().dis[3] - 100.0).abs() < 3.0, "and the link's constant: {}", eso.estimate().dis[3]);
}

#[test]
fn bad_bandwidths_and_non_finite_inputs_are_refused_and_change_nothing() {
    let m = NominalModel::default();
    let mut eso = Observer::new(&m, T, &eso_config(800.0, 2.0)).unwrap();
    for g in [0.0, -10.0, f64::NAN, f64::INFINITY, 2001.0] {
        assert!(matches!(eso.set_bandwidth(g), Err(ObserverError::Bandwidth { .. })), "g = {g}");
        assert!(Observer::new(&m, T, &eso_config(g, 2.0)).is_err(), "new with g = {g}");
    }
    assert_eq!(eso.bandwidth_rad_s(), 800.0);
    let mut x = Vector4::zeros();
    excited(&mut eso, &mut x, 0, 100);
    let before = *eso.estimate();
    let bad = State { q1_rad: f64::NAN, ..State::from_vector(&x) };
    assert_eq!(eso.update(&bad, 0.0).unwrap_err(), ObserverError::NonFinite);
    assert_eq!(eso.update(&State::from_vector(&x), f64::INFINITY).unwrap_err(), ObserverError::NonFinite);
    assert_eq!(eso.predict(f64::NAN).unwrap_err(), ObserverError::NonFinite);
    assert_eq!(*eso.estimate(), before, "nothing changed");
}

#[test]
fn the_split_form_equals_the_sequential_update_and_its_completion() {
    let m = NominalModel::default();
    let cfg = eso_config(1200.0, 2.0);
    let mut sequential = Observer::new(&m, T, &cfg).unwrap();
    let mut split = Observer::new(&m, T, &cfg).unwrap();
    let completion = Observer::completion_at(&m, T, &cfg, 1200.0).unwrap();
    let mut x = Vector4::zeros();
    let d = |s: f64| Vector4::new(0.0, 300.0 * (25.0 * s).sin(), 0.0, -80.0);
    let mut u_prev = 0.0;
    for k in 0..2000 {
        let t = k as f64 * T;
        // The torque assumed in advance differs from the one applied.
        let p = split.predict(u_prev + 1e-4).unwrap();
        let xs = State::from_vector(&x);
        let a = *sequential.update(&xs, u_prev).unwrap();
        let b = *split.complete(&xs, u_prev).unwrap();
        let c = completion.estimate(&p, &xs, u_prev);
        for (e, name) in [(b, "complete"), (c, "completion")] {
            let scale = 1.0 + a.dis.norm() + a.dis_dot.norm() * 1e-3 + a.dis_ddot.norm() * 1e-6;
            let diff = (e.dis - a.dis).norm()
                + (e.dis_dot - a.dis_dot).norm() * 1e-3
                + (e.dis_ddot - a.dis_ddot).norm() * 1e-6;
            assert!(diff < 1e-9 * scale, "cycle {k}: {name} differs by {diff}");
            let ds = (e.state.unwrap() - a.state.unwrap()).norm();
            assert!(ds < 1e-9, "cycle {k}: {name}'s state estimate differs by {ds}");
        }
        let u = excitation(t);
        plant_step(&m, &mut x, t, u, &d);
        u_prev = u;
    }
}

#[test]
fn its_velocities_are_quieter_than_the_difference_quotient_of_the_same_encoder() {
    // 16-bit angles: the difference quotient's noise against the ESO's, on the same moving plant.
    let m = NominalModel::default();
    let mut eso = ExtendedStateObserver::new(&m, T, &eso_config(1000.0, 2.0)).unwrap();
    let q = 2.0 * std::f64::consts::PI / 65536.0;
    let quantise = |v: f64| (v / q).round() * q;
    let mut x = Vector4::zeros();
    let (mut e_eso, mut e_diff, mut n) = (0.0, 0.0, 0.0);
    let (mut prev, mut u_prev) = (0.0, 0.0);
    for k in 0..4000 {
        let t = k as f64 * T;
        let meas = State { q1_rad: quantise(x[0]), q2_rad: quantise(x[2]), dq1_rad_s: 0.0, dq2_rad_s: 0.0 };
        let est = *eso.update(&meas, u_prev).unwrap();
        let u = 5.0 * excitation(t);
        u_prev = u;
        if k > 400 {
            e_eso += (est.state.unwrap()[1] - x[1]).powi(2);
            e_diff += ((meas.q1_rad - prev) / T - x[1]).powi(2);
            n += 1.0;
        }
        prev = meas.q1_rad;
        plant_step(&m, &mut x, t, u, &|_| Vector4::zeros());
    }
    let (eso_rms, diff_rms) = ((e_eso / n).sqrt(), (e_diff / n).sqrt());
    // Measured: 0.35 of the difference quotient's noise at g = 1000 rad/s.
    assert!(eso_rms < 0.5 * diff_rms, "ESO {eso_rms:.4} vs difference {diff_rms:.4} rad/s");
}
