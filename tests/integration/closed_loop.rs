//! Closed-loop behaviour of the in-process harness (the numbers of docs/design/control.md
//! section 5, as assertions).

use sea::lab::experiment::{REGULATION_POLES, TRACKING_POLES};
use sea::sim::run::{run, Run};
use sea_core::config::{ControllerKind, EnvironmentKind, ScenarioName, StateHold, VelocitySource};
use sea_core::Config;

use crate::support::shared;

fn config(scenario: ScenarioName, kind: ControllerKind, g: f64, poles: [f64; 4]) -> Config {
    let mut c = Config::default();
    c.scenario.name = scenario;
    c.controller.kind = kind;
    c.observer.bandwidth_rad_s = g;
    c.controller.poles_rad_s = poles;
    c
}

/// Perfect sensing on the nominal plant with a free link: nothing but the sampling is left.
fn ideal(mut c: Config) -> Config {
    c.plant.encoder.motor_counts_per_rev = 0;
    c.plant.encoder.link_counts_per_rev = 0;
    c.plant.encoder.noise_std_rad = 0.0;
    c.plant.encoder.velocity = VelocitySource::Exact;
    c.plant.environment.kind = EnvironmentKind::Free;
    c.observer.state_hold = StateHold::Model;
    // The free link runs away by design here; the position and speed limits would trip.
    c.supervisor.enabled = false;
    c
}

/// The robustness case of the issue: m2 +50 %, k -20 %, Coulomb/Stribeck
/// friction on the motor, sponge/metal contact, 16-bit encoders with noise.
fn perturbed(mut c: Config) -> Config {
    c.plant.model.m2_kgm2 = 6.0e-6;
    c.plant.model.k_nm_per_rad = 0.112;
    c.plant.coulomb_nm = 5e-4;
    c.plant.breakaway_nm = 8e-4;
    c
}

fn go(c: &Config) -> Run {
    c.validate().expect("valid test config");
    run(c).expect("run")
}

#[test]
fn nominal_plant_without_noise_tracks_sinusoids_to_sampling_precision() {
    let _g = shared();
    for scenario in [ScenarioName::Sine1Hz, ScenarioName::Sine5Hz] {
        let c = ideal(config(scenario, ControllerKind::Dfdob, 1000.0, TRACKING_POLES));
        let r = go(&c);
        let m = &r.summary.metrics;
        // Amplitude 3 mN m; measured 0.0002 mN m RMS at 5 Hz (7e-5 of the amplitude).
        assert!(m.rms_error_nm < 1e-4 * 3e-3, "{scenario:?}: rms {}", m.rms_error_nm);
        // The DOb sees no disturbance at all on this plant.
        let worst_d = r.trace.iter().fold(0.0_f64, |a, s| a.max(s.d1_hat_nm.abs()).max(s.d2_hat_nm.abs()));
        assert!(worst_d < 1e-12, "{scenario:?}: fictitious disturbance {worst_d}");
    }
}

#[test]
fn remaining_ideal_error_is_second_order_in_the_sample_period() {
    let _g = shared();
    // Halving T divides the residual by about four: it is the sampled-data
    // (zero-order hold) residue, not a modelling or algebra error.
    let err = |t: f64| {
        let mut c = ideal(config(ScenarioName::Sine5Hz, ControllerKind::Dfdob, 1000.0 * 5e-4 / t, TRACKING_POLES));
        c.timing.sample_period_s = t;
        go(&c).summary.metrics.rms_error_nm
    };
    let (e1, e2) = (err(5e-4), err(2.5e-4));
    let ratio = e1 / e2;
    assert!((3.0..5.5).contains(&ratio), "ratio {ratio} ({e1} / {e2})");
}

#[test]
fn perturbed_plant_stays_stable_and_beats_every_tuned_baseline_at_5_hz() {
    let _g = shared();
    let df = go(&perturbed(config(ScenarioName::Sine5Hz, ControllerKind::Dfdob, 1000.0, TRACKING_POLES)));
    let dm = &df.summary.metrics;
    assert!(dm.stable, "DF+DOb unstable");
    let limit = Config::default().controller.u_max_nm;
    assert!(df.trace.iter().all(|s| s.u_nm.abs() <= limit && s.f_spring_nm.is_finite()));
    // Bounded: the force the controller can know stays within 0.2 mN m of the goal after the fade-in.
    let k_nom = Config::default().nominal.k_nm_per_rad;
    let start = dm.metrics_start_s;
    let worst = df
        .trace
        .iter()
        .filter(|s| s.t_s >= start)
        .map(|s| (s.f_des_nm - k_nom * (s.q1_rad - s.q2_rad)).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.2e-3, "bounded: max sensed error {worst}");
    for kind in [ControllerKind::Pid, ControllerKind::Cascade, ControllerKind::Vdob] {
        let b = go(&perturbed(config(ScenarioName::Sine5Hz, kind, 1000.0, TRACKING_POLES)));
        let ratio = b.summary.metrics.rms_error_sensed_nm / dm.rms_error_sensed_nm;
        eprintln!(
            "{kind:?}: {:.4} mN m vs DF+DOb {:.4} mN m: {ratio:.2}x",
            b.summary.metrics.rms_error_sensed_nm * 1e3,
            dm.rms_error_sensed_nm * 1e3
        );
        // Measured: PID 2.6x, cascade 3.6x, velocity DOb 1.26x.
        assert!(ratio > 1.1, "{kind:?} is not clearly worse: {ratio}");
    }
}

#[test]
fn contact_with_sponge_and_metal_stays_stable_in_the_regulation_steps() {
    let _g = shared();
    for g in [100.0, 1000.0] {
        let r = go(&config(ScenarioName::Steps, ControllerKind::Dfdob, g, REGULATION_POLES));
        let m = &r.summary.metrics;
        assert!(m.stable, "g {g}");
        // Every step settles inside its hold, and the metal stop was reached.
        assert!(m.settling_time_max_s.is_some(), "g {g}: a step never settled");
        assert!(m.steady_state_error_nm.unwrap() < 0.02e-3, "g {g}: steady-state {:?}", m.steady_state_error_nm);
        let metal = Config::default().plant.environment.metal_q2_rad;
        assert!(r.trace.iter().any(|s| s.q2_rad > metal), "g {g}: never touched the metal");
    }
}

#[test]
fn d2_estimate_tracks_the_contact_torque() {
    let _g = shared();
    let r = go(&config(ScenarioName::Steps, ControllerKind::Dfdob, 1000.0, REGULATION_POLES));
    // Mean over the second half of every hold, where the contact torque is steady.
    let hold = Config::default().scenario.hold_s;
    let (mut num, mut n, mut scale) = (0.0, 0, 0.0_f64);
    for s in r.trace.iter().filter(|s| (s.t_s % hold) > 0.5 * hold) {
        num += s.d2_hat_nm - s.f_ext_nm;
        scale = scale.max(s.f_ext_nm.abs());
        n += 1;
    }
    let bias = num / n as f64;
    assert!(bias.abs() < 0.01 * scale, "mean d2^ - F_ext = {bias} N m (scale {scale})");
}

#[test]
fn higher_bandwidth_tracks_5_hz_better_with_a_noisier_control_and_a_smaller_flat_output() {
    let _g = shared();
    let hi = go(&config(ScenarioName::Sine5Hz, ControllerKind::Dfdob, 1000.0, TRACKING_POLES)).summary.metrics;
    let lo = go(&config(ScenarioName::Sine5Hz, ControllerKind::Dfdob, 100.0, TRACKING_POLES)).summary.metrics;
    assert!(hi.rms_error_nm < 0.6 * lo.rms_error_nm, "error {} vs {}", hi.rms_error_nm, lo.rms_error_nm);
    assert!(hi.u_noise_rms_nm > 3.0 * lo.u_noise_rms_nm, "noise {} vs {}", hi.u_noise_rms_nm, lo.u_noise_rms_nm);
    assert!(
        hi.flat_output_range_rad < lo.flat_output_range_rad,
        "y range {} vs {}",
        hi.flat_output_range_rad,
        lo.flat_output_range_rad
    );
}

#[test]
fn runs_are_deterministic() {
    let _g = shared();
    let c = config(ScenarioName::Chirp, ControllerKind::Dfdob, 500.0, TRACKING_POLES);
    let (a, b) = (go(&c), go(&c));
    assert_eq!(a.trace.len(), b.trace.len());
    assert!(a.trace.iter().zip(&b.trace).all(|(x, y)| x.u_nm.to_bits() == y.u_nm.to_bits()));
}

#[test]
fn a_bandwidth_change_mid_run_does_not_kick_the_force() {
    let _g = shared();
    let c = config(ScenarioName::Sine1Hz, ControllerKind::Dfdob, 100.0, TRACKING_POLES);
    let mut h = sea::sim::harness::Harness::new(&c).unwrap();
    let mut trace = Vec::new();
    for k in 0..8000 {
        if k == 4000 {
            let p = sea_core::msg::ParamsMsg {
                request_id: 1,
                dob_bandwidth_rad_s: 1000.0,
                poles_rad_s: TRACKING_POLES,
                ..Default::default()
            };
            h.apply_params(&p).unwrap();
        }
        trace.push(h.cycle());
    }
    // Largest sample-to-sample change of the spring torque around the change
    // vs. elsewhere: before it (g = 100) and after it (g = 1000 is noisier
    // by itself; what it does anyway is not a kick).
    let step = |i: usize| (trace[i + 1].f_spring_nm - trace[i].f_spring_nm).abs();
    let around = (3990..4040).map(step).fold(0.0, f64::max);
    let before = (3000..3990).map(step).fold(0.0, f64::max);
    let after = (4100..5000).map(step).fold(0.0, f64::max);
    assert!(around < 2.0 * before.max(after), "kick: {around} vs ordinary {before} before, {after} after");
}

#[test]
fn a_limit_violation_trips_the_supervisor_and_the_torque_stays_zero() {
    let _g = shared();
    // A free link under 7 mN m runs away and leaves the position window.
    let mut c = config(ScenarioName::Sine1Hz, ControllerKind::Dfdob, 1000.0, TRACKING_POLES);
    c.plant.environment.kind = EnvironmentKind::Free;
    let r = go(&c);
    let trip = r.summary.trip.as_ref().expect("tripped");
    assert_eq!(trip.code, 5, "{}", trip.reason);
    let after: Vec<_> = r.trace.iter().filter(|s| s.t_s >= trip.t_s).collect();
    assert!(!after.is_empty() && after.iter().all(|s| s.tripped && s.u_nm == 0.0));
    assert!(r.trace.iter().all(|s| s.u_nm.is_finite()));
}

#[test]
fn flat_output_does_not_wind_up_while_the_torque_saturates() {
    let _g = shared();
    // 12 mN m of torque cannot hold the 13 and 15 mN m steps; afterwards the
    // DF controller must recover as fast as a PID with anti-windup.
    let sat = |kind| {
        let mut c = config(ScenarioName::Steps, kind, 1000.0, REGULATION_POLES);
        c.plant.tau_max_nm = 0.012;
        c.controller.u_max_nm = 0.012;
        go(&c).summary.metrics
    };
    let (df, pid) = (sat(ControllerKind::Dfdob), sat(ControllerKind::Pid));
    assert!(df.rms_error_nm < 1.05 * pid.rms_error_nm, "DF {} vs PID {}", df.rms_error_nm, pid.rms_error_nm);
    assert!(df.max_error_nm < 3.05e-3, "max error {} (the unreachable 3 mN m only)", df.max_error_nm);
}
