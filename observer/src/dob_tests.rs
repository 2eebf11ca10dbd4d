//! Observer tests against a finely integrated nominal plant with known disturbances.
// Channel loops index several vectors at once; an index reads best there.
#![allow(clippy::needless_range_loop)]

use super::*;
use crate::split::V12;
use nalgebra::Vector4;
use sea_core::config::ObserverKind;
use sea_core::config::StateHold;
use sea_core::Config;

pub(crate) const T: f64 = 5e-4;

pub(crate) fn config(g: f64, hold: StateHold) -> ObserverConfig {
    ObserverConfig {
        kind: ObserverKind::Dob,
        bandwidth_rad_s: g,
        max_gt: 1.0,
        eso_velocity_ratio: 2.0,
        state_hold: hold,
    }
}

/// Integrate `x' = A x + B u - dis(t)` over one sample with RK4 (u held).
pub(crate) fn plant_step(m: &NominalModel, x: &mut Vector4<f64>, t: f64, u: f64, dis: &dyn Fn(f64) -> Vector4<f64>) {
    let (a, b) = (m.a(), m.b());
    let n = 50;
    let h = T / n as f64;
    let f = |t: f64, x: &Vector4<f64>| a * x + b * u - dis(t);
    for i in 0..n {
        let ti = t + i as f64 * h;
        let k1 = f(ti, x);
        let k2 = f(ti + h / 2.0, &(*x + k1 * (h / 2.0)));
        let k3 = f(ti + h / 2.0, &(*x + k2 * (h / 2.0)));
        let k4 = f(ti + h, &(*x + k3 * h));
        *x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
}

/// Excitation torque: a few mN m so the state actually moves.
pub(crate) fn excitation(t: f64) -> f64 {
    2e-3 * (2.0 * std::f64::consts::PI * 3.0 * t).sin() + 1e-3 * (2.0 * std::f64::consts::PI * 17.0 * t).sin()
}

/// Run the observer on the plant; returns (t, estimate, true dis, dis', dis'') per sample.
fn run(
    g: f64,
    hold: StateHold,
    seconds: f64,
    dis: &dyn Fn(f64) -> [Vector4<f64>; 3],
) -> Vec<(f64, Estimate, [Vector4<f64>; 3])> {
    run_excited(g, hold, seconds, 1.0, dis)
}

/// As [`run`] with the excitation torque scaled by `excite` (0 = the plant moves only by `dis`).
fn run_excited(
    g: f64,
    hold: StateHold,
    seconds: f64,
    excite: f64,
    dis: &dyn Fn(f64) -> [Vector4<f64>; 3],
) -> Vec<(f64, Estimate, [Vector4<f64>; 3])> {
    let m = NominalModel::default();
    let mut dob = DisturbanceObserver::new(&m, T, &config(g, hold)).unwrap();
    let mut x = Vector4::zeros();
    let mut u_prev = 0.0;
    let mut out = Vec::new();
    let steps = (seconds / T).round() as usize;
    for k in 0..steps {
        let t = k as f64 * T;
        let est = *dob.update(&State::from_vector(&x), u_prev).unwrap();
        out.push((t, est, dis(t)));
        let u = excite * excitation(t);
        plant_step(&m, &mut x, t, u, &|s| dis(s)[0]);
        u_prev = u;
    }
    out
}

fn unit(ch: usize) -> Vector4<f64> {
    let mut v = Vector4::zeros();
    v[ch] = 1.0;
    v
}

/// A physically plausible disturbance size per channel (units of x'):
/// 0.05 rad/s in the angle channels, 1 mN m in the torque channels.
fn size(ch: usize) -> f64 {
    let m = NominalModel::default();
    [0.05, 1e-3 / m.m1_kgm2, 0.05, 1e-3 / m.m2_kgm2][ch]
}

/// The intersample floor: the fictitious estimate the sampled observer shows
/// on a plant whose spring resonance is rung by this test's excitation
/// (measured: < 1e-5 N m in the torque channels, < 2e-2 rad/s in the angle
/// channels, which are only a health signal).
fn floor(ch: usize) -> f64 {
    let m = NominalModel::default();
    [2e-2, 1e-5 / m.m1_kgm2, 2e-2, 1e-5 / m.m2_kgm2][ch]
}

/// Continuous error of a type-3 observer for a disturbance step of size 1 at t = 0:
/// L^-1[s^2/(s+g)^3] = e^{-gt} (1 - 2gt + (gt)^2/2).
fn step_error(g: f64, t: f64) -> f64 {
    let a = g * t;
    (-a).exp() * (1.0 - 2.0 * a + 0.5 * a * a)
}

/// Feed the observer the exact samples of a polynomial state trajectory
/// `x(t) = p0 + p1 t + p2 t^2` with `u = 0`. The disturbance consistent with it,
/// `dis = A x - x'`, is then a polynomial of degree <= 2 in every channel, the
/// class the observer is designed for; its derivatives are analytic.
fn run_polynomial(g: f64, p: [Vector4<f64>; 3], seconds: f64) -> Vec<(f64, Estimate, [Vector4<f64>; 3])> {
    run_polynomial_with(g, StateHold::Foh, p, seconds)
}

fn run_polynomial_with(
    g: f64,
    hold: StateHold,
    p: [Vector4<f64>; 3],
    seconds: f64,
) -> Vec<(f64, Estimate, [Vector4<f64>; 3])> {
    let m = NominalModel::default();
    let a = m.a();
    let mut dob = DisturbanceObserver::new(&m, T, &config(g, hold)).unwrap();
    dob.reset(&State::from_vector(&p[0]));
    let steps = (seconds / T).round() as usize;
    (0..steps)
        .map(|k| {
            let t = k as f64 * T;
            let x = p[0] + p[1] * t + p[2] * (t * t);
            let dx = p[1] + p[2] * (2.0 * t);
            let est = if k == 0 { *dob.estimate() } else { *dob.update(&State::from_vector(&x), 0.0).unwrap() };
            let dis = a * x - dx;
            let dis_dot = a * dx - p[2] * 2.0;
            let dis_ddot = a * p[2] * 2.0;
            (t, est, [dis, dis_dot, dis_ddot])
        })
        .collect()
}

fn p0() -> Vector4<f64> {
    Vector4::new(0.012, 0.3, 0.004, -0.2)
}

fn p1() -> Vector4<f64> {
    Vector4::new(0.2, -1.5, 0.05, 0.8)
}

fn p2() -> Vector4<f64> {
    Vector4::new(-0.4, 2.0, 0.3, -1.0)
}

#[test]
fn converges_to_constant_disturbances_at_the_designed_rate_in_every_channel() {
    // A constant state is held exactly by any hold, so the sampled observer
    // must reproduce the continuous error dynamics at the samples.
    for g in [100.0, 500.0, 1000.0, 2000.0] {
        let trace = run_polynomial(g, [p0(), Vector4::zeros(), Vector4::zeros()], 0.1);
        for (t, est, truth) in &trace {
            for ch in 0..4 {
                let d = truth[0][ch];
                let want = d * (1.0 - step_error(g, *t));
                assert!(
                    (est.dis[ch] - want).abs() <= 1e-9 * d.abs().max(1.0),
                    "g {g} ch {ch} t {t}: {} vs {want}",
                    est.dis[ch]
                );
            }
        }
    }
}

#[test]
fn tracks_ramps_exactly_in_every_channel() {
    let g = 1000.0;
    let trace = run_polynomial(g, [p0(), p1(), Vector4::zeros()], 0.1);
    for (t, est, truth) in trace.iter().filter(|(t, _, _)| *t >= 0.03) {
        for ch in 0..4 {
            let scale = truth[0][ch].abs().max(1.0);
            assert!((est.dis[ch] - truth[0][ch]).abs() < 1e-7 * scale, "ch {ch} t {t}");
            assert!((est.dis_dot[ch] - truth[1][ch]).abs() < 1e-6 * truth[1][ch].abs().max(1.0), "ch {ch} t {t}");
            assert!(est.dis_ddot[ch].abs() < 1e-3 * g * truth[1][ch].abs().max(1.0), "ch {ch} t {t}");
        }
    }
}

#[test]
fn tracks_parabolas_and_their_derivatives_in_every_channel() {
    // The model reconstruction is exact for this class, so only the decaying
    // start-up transient remains (measured 7e-10 / 1.4e-6 / 2e-4 relative for
    // dis / dis' / dis'' after 30 ms); the linear hold leaves an O((gT)^2)
    // residue in the derivatives (measured 5e-5 / 5e-2 / 6).
    let g = 1000.0;
    for (hold, tol) in [(StateHold::Model, [1e-8, 1e-5, 1e-3]), (StateHold::Foh, [1e-4, 0.1, 10.0])] {
        let trace = run_polynomial_with(g, hold, [p0(), p1(), p2()], 0.1);
        let mut worst = [0.0_f64; 3];
        for (_, est, truth) in trace.iter().filter(|(t, _, _)| *t >= 0.03) {
            for ch in 0..4 {
                let pairs =
                    [(est.dis[ch], truth[0][ch]), (est.dis_dot[ch], truth[1][ch]), (est.dis_ddot[ch], truth[2][ch])];
                for (i, (e, w)) in pairs.iter().enumerate() {
                    worst[i] = worst[i].max((e - w).abs() / w.abs().max(1.0));
                }
            }
        }
        eprintln!("{hold:?}: worst relative errors {worst:?}");
        for i in 0..3 {
            assert!(worst[i] < tol[i], "{hold:?} derivative {i}: {}", worst[i]);
        }
    }
}

#[test]
fn tracks_a_parabolic_disturbance_on_the_moving_plant_in_every_channel() {
    // The same on a plant that moves under an excitation torque: the estimate
    // stays within the intersample floor of the true disturbance.
    for ch in 0..4 {
        let d = size(ch);
        let (c0, c1, c2) = (d, 8.0 * d, 60.0 * d);
        let trace = run(1000.0, StateHold::Foh, 0.2, &|t| {
            [unit(ch) * (c0 + c1 * t + c2 * t * t), unit(ch) * (c1 + 2.0 * c2 * t), unit(ch) * (2.0 * c2)]
        });
        for (t, est, truth) in trace.iter().filter(|(t, _, _)| *t > 0.03) {
            assert!(
                (est.dis[ch] - truth[0][ch]).abs() < floor(ch),
                "ch {ch} t {t} dis {} vs {}",
                est.dis[ch],
                truth[0][ch]
            );
        }
        let (_, last, _) = trace.last().unwrap();
        for other in (0..4).filter(|&o| o != ch) {
            assert!(last.dis[other].abs() < floor(other), "channel {other} leaks: {}", last.dis[other]);
        }
    }
}

#[test]
fn exact_model_without_disturbance_keeps_estimates_at_zero() {
    for hold in [StateHold::Model, StateHold::Foh, StateHold::Zoh] {
        let trace = run(1000.0, hold, 0.5, &|_| [Vector4::zeros(); 3]);
        let m = NominalModel::default();
        let worst = trace.iter().fold(0.0_f64, |a, (_, e, _)| {
            let t = e.torques(&m);
            a.max(t.d1_nm.abs()).max(t.d2_nm.abs())
        });
        // The excitation is 3 mN m at 3 and 17 Hz; the only estimate is the
        // intersample floor (FOH: 1e-5 N m, below one count of a 16-bit encoder
        // in spring torque, 1.3e-5 N m; ZOH is a hundred times worse).
        eprintln!("{hold:?}: largest fictitious torque {worst:.3e} N m");
        let bound = if hold == StateHold::Zoh { 2e-3 } else { 1e-5 };
        assert!(worst < bound, "{hold:?}: largest fictitious torque {worst} N m");
    }
}

#[test]
fn model_reconstruction_converges_close_to_the_designed_response() {
    // During the transient the model reconstruction uses estimates that are
    // still wrong, which perturbs the error dynamics a little (measured: at
    // most 0.4 / 4.8 / 19 % of the step away from the designed response at
    // g = 300 / 1000 / 2000 rad/s); it stays stable and exact in steady state.
    for (g, tol) in [(300.0, 0.01), (1000.0, 0.06), (2000.0, 0.2)] {
        let trace = run_polynomial_with(g, StateHold::Model, [p0(), Vector4::zeros(), Vector4::zeros()], 0.15);
        for (t, est, truth) in &trace {
            for ch in [1, 3] {
                let d = truth[0][ch];
                let want = d * (1.0 - step_error(g, *t));
                assert!((est.dis[ch] - want).abs() <= tol * d.abs(), "g {g} ch {ch} t {t}: {} vs {want}", est.dis[ch]);
            }
        }
        let (_, last, truth) = trace.last().unwrap();
        for ch in 0..4 {
            assert!((last.dis[ch] - truth[0][ch]).abs() < 1e-9 * truth[0][ch].abs().max(1.0), "g {g} ch {ch}");
        }
    }
}

#[test]
fn bandwidth_change_keeps_the_estimates_continuous() {
    let m = NominalModel::default();
    let mut dob = DisturbanceObserver::new(&m, T, &config(1000.0, StateHold::Foh)).unwrap();
    let mut x = Vector4::zeros();
    let mut u_prev = 0.0;
    let dis = |t: f64| Vector4::new(0.0, 30.0 * (20.0 * t).sin(), 0.0, 40.0 + 100.0 * t);
    let mut largest_step = 0.0_f64;
    for k in 0..2000 {
        let t = k as f64 * T;
        let before = *dob.estimate();
        if k == 1000 || k == 1500 {
            dob.set_bandwidth(if k == 1000 { 100.0 } else { 1500.0 }).unwrap();
            assert_eq!(*dob.estimate(), before, "estimate jumped at the change");
        }
        let est = *dob.update(&State::from_vector(&x), u_prev).unwrap();
        if k > 200 {
            largest_step = largest_step.max((est.dis[3] - before.dis[3]).abs());
            if k == 1001 || k == 1501 {
                // The value is continuous; only its slope changes with the new gains.
                assert!((est.dis[3] - before.dis[3]).abs() < floor(3), "kick at {k}: {}", est.dis[3] - before.dis[3]);
            }
        }
        let u = excitation(t);
        plant_step(&m, &mut x, t, u, &|s| dis(s));
        u_prev = u;
    }
    assert!(largest_step < floor(3), "largest per-sample change {largest_step}");
}

#[test]
fn bad_bandwidths_and_inputs_are_refused_without_changing_state() {
    let m = NominalModel::default();
    let c = Config::default();
    let mut dob = DisturbanceObserver::new(&m, T, &c.observer).unwrap();
    for g in [0.0, -5.0, f64::NAN, f64::INFINITY, 2000.1, 1e9] {
        assert!(dob.set_bandwidth(g).is_err(), "{g}");
        assert_eq!(dob.bandwidth_rad_s(), c.observer.bandwidth_rad_s);
    }
    let before = dob.clone().estimate;
    let bad = State { q1_rad: f64::NAN, ..State::default() };
    assert_eq!(dob.update(&bad, 0.0), Err(ObserverError::NonFinite));
    assert_eq!(dob.update(&State::default(), f64::INFINITY), Err(ObserverError::NonFinite));
    assert_eq!(dob.estimate, before);
}

proptest::proptest! {
    #[test]
    fn discrete_observer_is_stable_for_any_allowed_bandwidth(g in 0.1_f64..2000.0) {
        let m = NominalModel::default();
        let dob = DisturbanceObserver::new(&m, T, &config(g, StateHold::Foh)).unwrap();
        // Triple eigenvalue exp(-g T): the trace and determinant pin it down.
        let z = (-g * T).exp();
        proptest::prop_assert!((dob.error_dynamics_radius() - z).abs() < 1e-3, "foh {}", dob.error_dynamics_radius());
        let model = DisturbanceObserver::new(&m, T, &config(g, StateHold::Model)).unwrap();
        proptest::prop_assert!(model.error_dynamics_radius() < 1.0, "model {}", model.error_dynamics_radius());
    }
}

/// The largest |a - b| of two estimates relative to `scale` (per component group).
fn split_error(a: &Estimate, b: &Estimate, scale: &[f64; 3]) -> f64 {
    let groups = [(a.dis, b.dis), (a.dis_dot, b.dis_dot), (a.dis_ddot, b.dis_ddot)];
    groups.iter().zip(scale).map(|((x, y), s)| (x - y).abs().max() / s).fold(0.0, f64::max)
}

/// The split-phase form against the sequential update, for every hold: the
/// observer predicts with an assumed torque (the command) before the state is
/// measured, a separate [`Completion`] (the controller's) finishes it with the
/// measured state and the applied torque; bandwidth changes and re-seeds
/// happen on the way. Agreement to 1e-12 relative.
#[test]
fn split_phase_estimate_equals_the_sequential_update_for_every_hold() {
    let m = NominalModel::default();
    let dis = |t: f64| -> Vector4<f64> {
        let mut d = Vector4::zeros();
        d[1] = 2e-3 / m.m1_kgm2 * (7.0 * t).sin();
        d[3] = 3e-3 / m.m2_kgm2 * (3.0 * t).cos();
        d
    };
    for hold in [StateHold::Zoh, StateHold::Foh, StateHold::Model] {
        let cfg = config(500.0, hold);
        let mut sequential = DisturbanceObserver::new(&m, T, &cfg).unwrap();
        let mut split = DisturbanceObserver::new(&m, T, &cfg).unwrap();
        let mut completion = split.completion();
        let mut x = Vector4::zeros();
        let mut u_applied = 0.0;
        let mut prediction = split.predict(0.0).unwrap();
        let mut worst: f64 = 0.0;
        let mut estimates = Vec::new();
        for k in 0..4000 {
            let t = k as f64 * T;
            let state = State::from_vector(&x);
            let want = *sequential.update(&state, u_applied).unwrap();
            let got = completion.estimate(&prediction, &state, u_applied);
            let own = *split.complete(&state, u_applied).unwrap();
            estimates.push((want, got, own));
            // Requests between cycles, both sides at once.
            if k == 1000 || k == 2500 {
                let g = if k == 1000 { 900.0 } else { 230.0 };
                sequential.set_bandwidth(g).unwrap();
                split.set_bandwidth(g).unwrap();
                completion = split.completion();
                assert_eq!(completion.bandwidth_rad_s(), g);
            }
            if k == 3000 {
                sequential.reset(&state);
                split.reset(&state);
            }
            // The command differs from what the drive applies (clamp, late arrival).
            let u_cmd = 3e-3 * (2.0 * std::f64::consts::PI * 5.0 * t).sin();
            u_applied = if k % 7 == 0 { 0.8 * u_cmd } else { u_cmd };
            prediction = split.predict(u_cmd).unwrap();
            plant_step(&m, &mut x, t, u_applied, &|s| dis(s));
        }
        let scale = |f: fn(&Estimate) -> f64| estimates.iter().map(|(w, _, _)| f(w)).fold(1e-30, f64::max);
        let s = [scale(|e| e.dis.abs().max()), scale(|e| e.dis_dot.abs().max()), scale(|e| e.dis_ddot.abs().max())];
        for (want, got, own) in &estimates {
            worst = worst.max(split_error(want, got, &s)).max(split_error(want, own, &s));
        }
        assert!(worst < 1e-12, "{hold:?}: split vs sequential {worst:e}");
    }
}

#[test]
fn a_prediction_completes_exactly_whatever_torque_it_assumed() {
    let m = NominalModel::default();
    let mut dob = DisturbanceObserver::new(&m, T, &config(700.0, StateHold::Model)).unwrap();
    let c = dob.completion();
    let x = State { q1_rad: 0.01, dq1_rad_s: 0.3, q2_rad: 0.004, dq2_rad_s: -0.1 };
    dob.update(&x, 1e-3).unwrap();
    let a = dob.predict(0.0).unwrap();
    let b = dob.predict(5e-3).unwrap();
    let next = State { q1_rad: 0.0101, ..x };
    let (ea, eb) = (c.estimate(&a, &next, 2e-3), c.estimate(&b, &next, 2e-3));
    let scale = [ea.dis.abs().max(), ea.dis_dot.abs().max(), ea.dis_ddot.abs().max()];
    assert!(split_error(&ea, &eb, &scale) < 1e-12);
    assert!(dob.predict(f64::NAN).is_err());
}

/// The request -> answer step of the stage: the change applies from the
/// next cycle's prediction, a refusal names the field and changes nothing.
#[test]
fn the_stage_answers_parameter_requests() {
    let c = Config::default();
    let mut stage = crate::stage::ObserverStage::new(&c).unwrap();
    let ok = sea_core::msg::ParamsMsg::from_config(&c);
    let ack = stage.on_params(&sea_core::msg::ParamsMsg { request_id: 3, dob_bandwidth_rad_s: 300.0, ..ok }, 10, 99);
    assert_eq!((ack.request_id, ack.accepted, ack.seq, ack.t_ns, ack.dob_bandwidth_rad_s), (3, 1, 11, 99, 300.0));
    let ack = stage.on_params(&sea_core::msg::ParamsMsg { request_id: 4, dob_bandwidth_rad_s: -1.0, ..ok }, 11, 100);
    assert_eq!((ack.accepted, ack.dob_bandwidth_rad_s), (0, 300.0));
    assert!(ack.text.as_string().contains("dob_bandwidth_rad_s"), "{}", ack.text.as_string());
}

#[test]
fn the_own_dynamics_are_block_diagonal_and_their_product_is_the_dense_one_bit_for_bit() {
    let model = Config::default().nominal;
    for hold in [StateHold::Zoh, StateHold::Foh, StateHold::Model] {
        for g in [50.0, 500.0, 2000.0] {
            let dob = DisturbanceObserver::new(&model, T, &config(g, hold)).expect("observer");
            let blocks = dob.m.phi_w_blocks.expect("exp(F3 t) (x) I4 has the block shape");
            for k in 0..200u32 {
                // Values over many magnitudes and both signs.
                let w = V12::from_fn(|i, _| ((k * 12 + i as u32) as f64 * 0.7).sin() * 10f64.powi((i as i32 % 7) - 3));
                let (fast, dense) = (blocks.mul(&w), dob.m.phi_w * w);
                assert_eq!(fast.map(f64::to_bits), dense.map(f64::to_bits), "g {g} {hold:?}");
            }
        }
    }
}
