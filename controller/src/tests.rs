//! Unit tests of the controllers' algebra; closed-loop behaviour is tested in tests/.

use super::*;
use sea_core::model::DisturbanceTorques;
use sea_core::NominalModel;

#[test]
fn flat_references_satisfy_the_model_equations() {
    // With x = x_ref and u = u_ref the nominal model's accelerations must be
    // those of the references: the link equation gives y'', the spring torque is F.
    let m = NominalModel::default();
    let (y, yd) = (0.01, -0.3);
    let f = [0.007, 0.02, -1.5];
    let (d1, d2) = (2e-4, 5e-3);
    let r = DfDob::references(&m, y, yd, f, d1, d2);
    let x = r.x_ref;
    assert!((m.k_nm_per_rad * (x[0] - x[2]) - f[0]).abs() < 1e-15);
    // link: m2 q2'' = k (q1 - q2) - b2 q2' - d2  =>  q2'' = y''
    let q2dd = (m.k_nm_per_rad * (x[0] - x[2]) - m.b2_nms_per_rad * x[3] - d2) / m.m2_kgm2;
    assert!((q2dd - r.y_ddot).abs() < 1e-9 * r.y_ddot.abs());
    // motor: m1 q1'' = u - k (q1 - q2) - b1 q1' - d1  =>  q1'' = y'' + F''/k
    let q1dd = (r.u_ref_nm - m.k_nm_per_rad * (x[0] - x[2]) - m.b1_nms_per_rad * x[1] - d1) / m.m1_kgm2;
    assert!((q1dd - (r.y_ddot + f[2] / m.k_nm_per_rad)).abs() < 1e-6 * q1dd.abs());
}

#[test]
fn every_controller_refuses_non_finite_input() {
    let config = Config::default();
    for kind in ControllerKind::ALL {
        let mut c = config.clone();
        c.controller.kind = kind;
        let mut ctrl = AnyController::from_config(&c).unwrap();
        let bad_state = ControlInput { x: State { q2_rad: f64::NAN, ..State::default() }, ..ControlInput::default() };
        assert!(ctrl.step(&bad_state).is_err(), "{kind:?}");
        let bad_ref = ControlInput {
            reference: ForceRef { f_nm: f64::INFINITY, ..ForceRef::default() },
            ..ControlInput::default()
        };
        assert!(ctrl.step(&bad_ref).is_err(), "{kind:?}");
        let bad_est = ControlInput {
            disturbance: Some(DisturbanceTorques { d2_nm: f64::NAN, ..DisturbanceTorques::default() }),
            ..ControlInput::default()
        };
        assert!(ctrl.step(&bad_est).is_err(), "{kind:?}");
        // and still works afterwards
        let ok = ctrl.step(&ControlInput::default()).unwrap();
        assert!(ok.u_nm.is_finite());
    }
}

#[test]
fn output_never_exceeds_the_limit() {
    let config = Config::default();
    for kind in ControllerKind::ALL {
        let mut c = config.clone();
        c.controller.kind = kind;
        let mut ctrl = AnyController::from_config(&c).unwrap();
        for i in 0..200 {
            let input = ControlInput {
                reference: ForceRef { f_nm: if i % 2 == 0 { 1.0 } else { -1.0 }, df_nm_s: 50.0, ddf_nm_s2: 1e4 },
                ..ControlInput::default()
            };
            let out = ctrl.step(&input).unwrap();
            assert!(out.u_nm.abs() <= c.controller.u_max_nm, "{kind:?}: {}", out.u_nm);
            assert!(out.saturated);
        }
    }
}

#[test]
fn reset_seeds_the_flat_output_from_the_measured_state() {
    let c = Config::default();
    let mut ctrl = AnyController::from_config(&c).unwrap();
    let x = State { q1_rad: 0.3 + 0.005 / 0.14, dq1_rad_s: 0.1, q2_rad: 0.3, dq2_rad_s: 0.1 };
    ctrl.reset(&x);
    // Holding the measured spring torque with its disturbance estimate: no kick.
    let f = c.nominal.spring_torque_nm(&x);
    let input = ControlInput {
        x,
        reference: ForceRef { f_nm: f, ..ForceRef::default() },
        disturbance: Some(DisturbanceTorques { d2_nm: f - c.nominal.b2_nms_per_rad * 0.1, ..Default::default() }),
    };
    let out = ctrl.step(&input).unwrap();
    assert!((out.y_rad - 0.3).abs() < 1e-12);
    assert!((out.u_nm - (f + c.nominal.b1_nms_per_rad * 0.1)).abs() < 1e-9, "u {}", out.u_nm);
}

#[test]
fn pole_requests_change_the_gain_and_bad_ones_are_refused() {
    use sea_core::msg::ParamsMsg;
    let c = Config::default();
    let mut stage = crate::stage::ControllerStage::new(&c).unwrap();
    let ok = ParamsMsg {
        request_id: 1,
        dob_bandwidth_rad_s: 500.0,
        poles_rad_s: [-120.0, -120.0, -125.0, -125.0],
        ..Default::default()
    };
    assert!(stage.apply(&ok).is_ok());
    let bad = ParamsMsg { poles_rad_s: [-120.0, 5.0, -125.0, -125.0], ..ok };
    assert!(stage.apply(&bad).is_err());
    // The accepted poles stay in force: re-applying them is a no-op success.
    assert!(stage.apply(&ok).is_ok());
    // The request -> answer step: a refusal names the field and changes nothing,
    // an acceptance reports the poles and the cycle it applies from.
    let refused = stage.on_params(&ParamsMsg { request_id: 7, ..bad }, 40, 123);
    assert_eq!((refused.request_id, refused.accepted, refused.seq, refused.t_ns), (7, 0, 40, 123));
    assert!(refused.text.as_string().contains("poles_rad_s"), "{}", refused.text.as_string());
    assert_eq!(refused.poles_rad_s, ok.poles_rad_s);
    let accepted = stage.on_params(&ParamsMsg { request_id: 8, ..ok }, 41, 124);
    assert_eq!((accepted.request_id, accepted.accepted, accepted.seq), (8, 1, 41));
    assert_eq!(accepted.poles_rad_s, ok.poles_rad_s);
}

/// The horizon's linear deflection law is the controller's own degraded step
/// (flat output on the measured link, d2 the quasi-static link balance),
/// written in another form: the two agree for any state and force goal.
#[test]
fn the_deflection_law_is_the_degraded_step() {
    let m = NominalModel::default();
    let mut c =
        DfDob::new(&m, 5e-4, &[-75.0, -75.0, -100.0, -100.0], sea_core::config::GainDesign::Continuous, 1.0, false)
            .unwrap();
    let cases = [
        (State { q1_rad: 0.05, dq1_rad_s: 0.3, q2_rad: 0.01, dq2_rad_s: -0.2 }, [0.007, 0.02, -1.5], 2e-4),
        (State { q1_rad: -0.02, dq1_rad_s: -1.1, q2_rad: 0.003, dq2_rad_s: 0.7 }, [0.001, -0.3, 40.0], -1e-3),
        (State::default(), [0.0, 0.0, 0.0], 0.0),
    ];
    for (x, f, d1) in cases {
        let r = ForceRef { f_nm: f[0], df_nm_s: f[1], ddf_nm_s2: f[2] };
        let (g, u_ff) = c.deflection_law(&r, d1);
        let law = u_ff - (g[0] * x.q1_rad + g[1] * x.dq1_rad_s + g[2] * x.q2_rad + g[3] * x.dq2_rad_s);
        c.reset(&x);
        let d2 = m.spring_torque_nm(&x) - m.b2_nms_per_rad * x.dq2_rad_s;
        let disturbance = Some(DisturbanceTorques { d1_nm: d1, d2_nm: d2, ..Default::default() });
        let step = c.step(&ControlInput { x, reference: r, disturbance }).unwrap().u_nm;
        assert!((law - step).abs() < 1e-12 * (1.0 + step.abs()), "{law} vs {step}");
    }
}
