//! A dashboard filled with fixed, synthetic data: 4 s of a 1 Hz force sine,
//! four live processes, an enabled heartbeat. For the snapshot test and the
//! frame-time benchmark.

use sea_core::msg::{CommandMsg, PredictionMsg, Role, SafetyMsg, StateMsg, StatusMsg, Text};
use sea_core::Config;

use crate::app::App;

/// The demo dashboard.
pub fn app() -> App {
    let c = Config::default();
    let mut app = App::new("demo", &c);
    app.now_ns = 10_000_000_000;
    for (i, role) in [Role::DriveIo, Role::Observer, Role::Controller, Role::Supervisor].into_iter().enumerate() {
        for k in 0..2u64 {
            app.on_status(&StatusMsg {
                role: role as u32,
                pid: 100 + i as u32,
                t_ns: app.now_ns - 200_000_000 + k * 100_000_000,
                cycles: 19_600 + k * 200,
                misses: i as u64,
                latency_ns: [20_000, 40_000 + 10_000 * i as u64, 90_000, 120_000],
                cpu_ns: 0,
                ..Default::default()
            });
        }
    }
    for k in 0..8000u64 {
        let t = k as f64 * c.timing.sample_period_s;
        let f = 0.007 + 0.003 * (2.0 * std::f64::consts::PI * t).sin();
        let q2 = 0.01;
        app.on_state(&StateMsg { seq: k, x: [q2 + f / c.nominal.k_nm_per_rad, 0.0, q2, 0.0], ..Default::default() });
        app.on_prediction(&PredictionMsg { seq: k, bandwidth_rad_s: 500.0, ..Default::default() });
        let disturbance = [0.0, f, 0.0, 0.0];
        app.on_command(&CommandMsg {
            seq: k,
            u_nm: f * 1.1,
            y_rad: q2,
            f_des: [f, 0.0, 0.0],
            disturbance,
            ..Default::default()
        });
    }
    app.on_safety(&SafetyMsg { seq: 7999, enable: 1, text: Text::new(""), ..Default::default() });
    app.event("torque enabled");
    app.event("sent: g = 594 rad/s");
    app.event("g = 594 rad/s: applied at cycle 7001");
    app
}
