//! How the loop degrades when messages are lost, in-process and
//! deterministic (the harness's [`Drops`]: the same stages as the
//! processes, with a stalled or dead process's messages not delivered):
//! commands (drive-io runs on the controller's horizon, then the safe
//! state), predictions (the controller extrapolates, then runs as a
//! deflection controller and blends back), heartbeats (drive-io runs on the
//! supervisor's lease, then the safe state). Also why the extrapolation is
//! a fit: measured against the true contact torque.

use controller::extrapolate::DisturbanceHistory;
use sea::sim::harness::{Drops, Harness, Sample};
use sea_core::config::Extrapolation;
use sea_core::msg::{HorizonMsg, PredictionMsg, SafetyMsg, STATE_FLAG_HORIZON, STATE_FLAG_SAFE};
use sea_core::Config;

use crate::support::shared;

fn config(scenario: &str) -> Config {
    Config::load(None, &[format!("scenario.name=\"{scenario}\"")]).unwrap()
}

/// Run `cycles` with `drops`; the samples.
fn run(c: &Config, drops: Drops, cycles: usize) -> Vec<Sample> {
    let mut h = Harness::new(c).unwrap();
    h.set_drops(drops);
    (0..cycles).map(|_| h.cycle()).collect()
}

fn error(s: &Sample) -> f64 {
    (s.f_spring_nm - s.f_des_nm).abs()
}

/// Largest |force error| over `range` of a run.
fn worst(t: &[Sample], range: std::ops::Range<usize>) -> f64 {
    t[range].iter().map(error).fold(0.0, f64::max)
}

const FROM: u64 = 1300;

#[test]
fn commands_lost_from_the_next_cycle_on_run_on_the_same_horizon_whenever_the_drops_are_set() {
    let _g = shared();
    let c = config("sine-5hz");
    let lost = FROM..FROM + 24;
    let from_the_start = run(&c, Drops::commands_in(lost.clone()), 1400);
    let mut h = Harness::new(&c).unwrap();
    let mut late: Vec<Sample> = (0..FROM).map(|_| h.cycle()).collect();
    h.set_drops(Drops::commands_in(lost));
    late.extend((FROM..1400).map(|_| h.cycle()));
    assert!(late[FROM as usize..].iter().any(|s| s.period_flags & STATE_FLAG_HORIZON != 0), "ran on the horizon");
    assert_eq!(late, from_the_start, "drops set just before the lost commands: the same run");
}

#[test]
fn a_controller_stall_within_its_budget_runs_on_the_horizon_at_a_small_error() {
    let _g = shared();
    for scenario in ["sine-1hz", "sine-5hz"] {
        let c = config(scenario);
        let budget = u64::from(c.drive.command_budget_cycles);
        let clean = run(&c, Drops::default(), 1500);
        let t = run(&c, Drops::commands_in(FROM..FROM + budget), 1500);
        let stall = FROM as usize..(FROM + budget) as usize;
        assert!(
            t[stall.clone()].iter().all(|s| s.period_flags & STATE_FLAG_HORIZON != 0),
            "{scenario}: on the horizon"
        );
        assert!(t.iter().skip(100).all(|s| s.period_flags & STATE_FLAG_SAFE == 0), "{scenario}: never safe");
        let (during, normal) = (worst(&t, stall.start..stall.end + 50), worst(&clean, stall.start..stall.end + 50));
        eprintln!("{scenario}: worst error over the stall and after {during:.2e} vs {normal:.2e} N m without it");
        assert!(during <= normal + 0.15e-3, "{scenario}: {during:.2e} vs {normal:.2e} N m");
    }
}

#[test]
fn a_controller_lost_beyond_its_budget_puts_drive_io_in_the_safe_state_at_once() {
    let _g = shared();
    let c = config("sine-1hz");
    let budget = u64::from(c.drive.command_budget_cycles);
    let t = run(&c, Drops::commands_in(FROM..FROM + 100), 1500);
    let safe_from = t.iter().position(|s| s.period_flags & STATE_FLAG_SAFE != 0 && s.t_s > 0.1).unwrap() as u64;
    assert_eq!(safe_from, FROM + budget, "the first safe period is the one after the budget");
    assert!(t[(FROM + budget) as usize..(FROM + 100) as usize].iter().all(|s| s.u_nm == 0.0));
    // drive-io's misses in a row trip the supervisor (in-process it sees the
    // controller answer, so the trip is the miss streak): torque stays off
    // after commands come back, until a reset.
    let streak = u64::from(c.supervisor.miss_streak_max);
    assert!(t[(FROM + streak + 2) as usize..].iter().all(|s| s.tripped && s.u_nm == 0.0));
}

#[test]
fn an_observer_stall_within_its_budget_is_extrapolated_at_a_small_error() {
    let _g = shared();
    for scenario in ["sine-1hz", "sine-5hz"] {
        let c = config(scenario);
        let budget = u64::from(c.supervisor.observer_budget_cycles);
        let clean = run(&c, Drops::default(), 1500);
        let t = run(&c, Drops::predictions_in(FROM..FROM + budget), 1500);
        let window = FROM as usize..(FROM + budget + 50) as usize;
        let (during, normal) = (worst(&t, window.clone()), worst(&clean, window));
        eprintln!("{scenario}: observer stall: worst error {during:.2e} vs {normal:.2e} N m without it");
        assert!(during <= normal + 0.15e-3, "{scenario}: {during:.2e} vs {normal:.2e} N m");
        assert!(t.iter().skip(100).all(|s| !s.tripped && s.period_flags & STATE_FLAG_SAFE == 0));
    }
}

#[test]
fn a_supervisor_stall_within_the_lease_costs_nothing_and_beyond_it_the_safe_state() {
    let _g = shared();
    let c = config("sine-1hz");
    let lease = u64::from(c.supervisor.lease_cycles);
    let clean = run(&c, Drops::default(), 1500);
    let t = run(&c, Drops::heartbeats_in(FROM..FROM + lease), 1500);
    let same = clean.iter().zip(&t).all(|(a, b)| a.u_nm.to_bits() == b.u_nm.to_bits());
    assert!(same, "a stall within the lease changes nothing");
    let t = run(&c, Drops::heartbeats_in(FROM..FROM + lease + 20), 1500);
    // The heartbeat of FROM - 1 leases up to FROM - 1 + lease.
    let safe_from = t.iter().skip(100).position(|s| s.period_flags & STATE_FLAG_SAFE != 0).unwrap() as u64 + 100;
    assert_eq!(safe_from, FROM + lease);
}

/// The disturbance 12 cycles ahead, extrapolated from the complete estimates
/// the controller had, against the true contact torque then: the fit is
/// 10-30x closer than the observer's own derivatives (whose noise the
/// quadratic term amplifies) with this sensing.
#[test]
fn late_heartbeats_within_the_lease_cost_nothing_and_beyond_it_the_safe_state() {
    let _g = shared();
    let c = config("sine-1hz");
    let lease = u64::from(c.supervisor.lease_cycles);
    let clean = run(&c, Drops::default(), 2200);
    // Each heartbeat of 200 cycles arrives lease - 1 cycles late: the newest one
    // drive-io holds still leases the cycle, so nothing changes.
    let t = run(&c, Drops::heartbeats_late(FROM..FROM + 200, lease - 1), 2200);
    let same = clean.iter().zip(&t).all(|(a, b)| a.u_nm.to_bits() == b.u_nm.to_bits());
    assert!(same, "late heartbeats within the lease change nothing");
    // Later than the lease: from the first cycle its lease no longer covers, the safe state.
    let t = run(&c, Drops::heartbeats_late(FROM..FROM + 200, lease + 10), 2200);
    let safe_from =
        FROM + t[FROM as usize..].iter().position(|s| s.period_flags & STATE_FLAG_SAFE != 0).unwrap() as u64;
    assert_eq!(safe_from, FROM + lease, "the heartbeat of FROM - 1 leases up to FROM - 1 + lease");
    assert!(t[safe_from as usize..(FROM + lease + 10) as usize].iter().all(|s| s.period_flags & STATE_FLAG_SAFE != 0));
    // The heartbeats after the delayed ones queue behind them; once they are
    // through (FROM + 199 + lease + 10), the leases cover the cycles again: torque comes back.
    assert!(t[(FROM + 300) as usize..].iter().all(|s| s.period_flags & STATE_FLAG_SAFE == 0), "torque back");
}

#[test]
fn the_fit_extrapolates_the_disturbance_far_better_than_the_derivatives() {
    let _g = shared();
    for scenario in ["sine-1hz", "sine-5hz", "steps"] {
        let c = config(scenario);
        let t = c.timing.sample_period_s;
        // The stages one by one, to keep each cycle's complete estimate and the truth.
        let mut drive = drive_io::stage::DriveStage::new(&c);
        let mut obs = observer::stage::ObserverStage::new(&c).unwrap();
        let mut ctl = controller::stage::ControllerStage::new(&c).unwrap();
        let (mut estimates, mut truth) = (Vec::new(), Vec::new());
        let mut prediction: Option<PredictionMsg> = None;
        let mut horizon = HorizonMsg::default();
        for k in 0..8000u64 {
            let s = drive.sample(0, 0);
            truth.push(s.truth[5]);
            if let Some(seed) = obs.on_state(&s, 0) {
                prediction = Some(seed);
            }
            let cmd = ctl.on_inputs(&s, prediction.as_ref(), 0);
            ctl.horizon(k, 0, &mut horizon);
            drive.offer_horizon(&horizon);
            estimates.push(cmd.torques());
            prediction = obs.predict(Some(&cmd), 0);
            let lease = SafetyMsg { seq: k, enable: 1, lease_seq: k + 10, ..Default::default() };
            let f = drive.decide(Some((cmd.u_nm, 0.0)), Some(&lease));
            drive.finish(f);
        }
        let ahead = 12;
        let rms = |how: Extrapolation, window: usize| {
            let mut h = DisturbanceHistory::new(how, window, t);
            let mut sum = 0.0;
            let mut n = 0.0;
            for (k, d) in estimates.iter().enumerate().take(estimates.len() - ahead) {
                h.push(k as u64, *d);
                if k >= 2000 {
                    sum += (h.at((k + ahead) as u64).unwrap().d2_nm - truth[k + ahead]).powi(2);
                    n += 1.0;
                }
            }
            (sum / n).sqrt()
        };
        let fit = rms(Extrapolation::Fit, c.controller.fit_window_cycles as usize);
        let derivatives = rms(Extrapolation::Derivatives, 2);
        eprintln!("{scenario}: 12 cycles ahead, RMS error fit {fit:.2e}, derivatives {derivatives:.2e} N m");
        assert!(fit < 0.15 * derivatives, "{scenario}: fit {fit:.2e} vs derivatives {derivatives:.2e}");
        assert!(fit < 0.3e-3, "{scenario}: fit {fit:.2e} N m");
    }
}

/// Impacts on the metal stop (sine-1hz, sponge and stop): the command
/// stays off the torque clamp and the force error bounded.
/// - The resume blend: the observer stopped for 1 s (the trip), the link
///   drifted free, 0.19 rad from the sponge; the reset starts the sine again
///   (its fade-in from the measured force), which brings the link into the
///   metal stop at 7.4 rad/s (at over 10 rad/s when the sine went on at the
///   phase it had reached). Before the controller capped the feed-forward's
///   share of following the link (`controller::dfdob::FOLLOW_SHARE`) this
///   hit the clamp (u within 3 ms from -30 to +28 mN m on the stack);
///   measured now: max |u| 16 mN m, force error 0.9 mN m at the impact.
/// - The scenario's fade-in at twice its rate (`onset_s` halved), through the
///   sponge onto the stop: max |u| 11 mN m, error 0.08 mN m.
#[test]
fn impacts_on_the_metal_stop_stay_off_the_torque_clamp_with_a_bounded_force_error() {
    let _g = shared();
    use sea_core::msg::{OperatorAction, OperatorMsg};
    let c = config("sine-1hz");
    let (u_max, stop) = (c.controller.u_max_nm, c.plant.environment.metal_q2_rad);
    let check = |name: &str, t: &[Sample], u_bound: f64, error_bound: f64, speed: f64| {
        assert!(t.iter().any(|s| s.q2_rad > stop), "{name}: the link reaches the metal stop");
        let fastest = t.iter().map(|s| s.dq2_rad_s).fold(0.0, f64::max);
        assert!(fastest > speed, "{name}: it arrives at {fastest:.1} rad/s");
        let u = t.iter().map(|s| s.u_nm.abs()).fold(0.0, f64::max);
        assert!(t.iter().all(|s| !s.saturated) && u <= u_bound * u_max, "{name}: max |u| {u:e} N m");
        let e = worst(t, 0..t.len());
        eprintln!("{name}: arrives at {fastest:.1} rad/s, max |u| {u:.2e} N m, force error {e:.2e} N m");
        assert!(e <= error_bound, "{name}: force error {e:e} N m");
    };
    // The resume blend.
    let stall = 2500..4500;
    let mut h = Harness::new(&c).unwrap();
    h.set_drops(Drops::observer_stalled(stall.clone()));
    let reset_at = stall.end + 40;
    let mut t = Vec::new();
    for k in 0..reset_at + 1000 {
        if k == reset_at {
            h.operator(&OperatorMsg { request_id: 7, action: OperatorAction::Reset as u32, ..Default::default() });
        }
        t.push(h.cycle());
    }
    assert!(t[stall.start as usize + 100].tripped, "the stall trips");
    let after = &t[reset_at as usize..];
    assert!(after[10..].iter().all(|s| !s.tripped), "the reset enables torque");
    assert!(after[0].q2_rad < -0.15, "the link drifted free: {}", after[0].q2_rad);
    check("resume blend", after, 0.85, 2.0e-3, 5.0);
    // The fade-in at twice its rate.
    let mut fast = c.clone();
    fast.scenario.onset_s *= 0.5;
    let t = run(&fast, Drops::default(), 1500);
    check("fade-in at twice the rate", &t, 0.5, 0.15e-3, 0.0);
}

/// Torque back after the safe state starts a built-in scenario again from its
/// beginning. While torque was off the link swung off its stop; resumed at
/// the level the steps had reached (up to 15 mN m) it came back at up to
/// 70 rad/s and the impact bent the spring past its limit (0.37 rad against
/// 0.15) after 92 of 300 resets over the sequence. From the first level
/// (0.25 mN m) it comes back gently: no reset trips, and the deflection
/// stays at what the sequence reaches without a trip (0.107 rad).
#[test]
fn torque_back_after_a_trip_starts_the_steps_again_and_the_link_comes_back_to_its_stop_gently() {
    let _g = shared();
    use sea_core::msg::{OperatorAction, OperatorMsg, Role};
    let c = config("steps");
    let limit = c.supervisor.deflection_max_rad;
    let deflection = |s: &Sample| (s.q1_meas_rad - s.q2_meas_rad).abs();
    let mut h = Harness::new(&c).unwrap();
    let mut nominal = 0.0f64;
    let mut snapshots = Vec::new();
    for k in 0..30_000u64 {
        if k >= 4_000 && k % 1_300 == 0 {
            snapshots.push((k, h.clone()));
        }
        nominal = nominal.max(deflection(&h.cycle()));
    }
    assert!(nominal < 0.11, "the sequence without a trip: {nominal} rad");
    for (k, mut h) in snapshots {
        h.spread_trip_at(k, supervisor::Trip::Stale { role: Role::Controller, cycles: 41, woke_late_us: 30_000 });
        let mut worst = 0.0f64;
        for j in 0..20_000u64 {
            if j == 100 {
                h.operator(&OperatorMsg { request_id: k, action: OperatorAction::Reset as u32, ..Default::default() });
            }
            let s = h.cycle();
            if j > 200 {
                assert!(!s.tripped, "trip at {k}: tripped again {j} cycles on: {:?}", h.trip());
            }
            worst = worst.max(deflection(&s));
        }
        assert!(worst <= nominal + 1e-3 && worst < limit, "trip at {k}: deflection up to {worst} rad");
    }
}
