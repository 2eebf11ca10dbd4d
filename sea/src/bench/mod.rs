//! The benchmarks (timing; results belong in docs/results/, never in tests).
//! Here: `sea bench core|sim`, timing of the pure cores; the stack's in
//! `faults`, `floor`, `ipc`, `pipeline`, `tracking` and `soak`. Every
//! benchmark reports the CPU steal of its own run (`sea bench` adds it), and
//! one of the stack refuses a ratio from a run that is not comparable
//! ([`refusal`]).

pub(crate) mod faults;
pub(crate) mod floor;
pub(crate) mod ipc;
pub(crate) mod pipeline;
pub(crate) mod soak;
pub(crate) mod tracking;

use std::hint::black_box;
use std::time::Instant;

use controller::{AnyController, ControlInput, ForceController};
use observer::DisturbanceObserver;
use sea_core::scenario::Scenario;
use sea_core::{Config, State};
use serde::Serialize;

use crate::record::export::Cycles;
use crate::sim::harness::Harness;

/// The largest share of a run's cycles that may be lost to the safe state
/// or to misses for its ratios to be compared with the floor or with the
/// in-process run.
pub(crate) const LOST_SHARE_MAX: f64 = 0.01;

/// The supervisor's trips in a run, in order (each text once, as it settled).
pub(crate) fn trips_of(cycles: &Cycles) -> Vec<String> {
    let mut trips: Vec<String> = Vec::new();
    let mut latched = 0;
    for h in cycles.safeties.values() {
        match (h.trip_code, latched) {
            (0, _) => {}
            (c, l) if c == l => {
                if let Some(t) = trips.last_mut() {
                    *t = h.text.as_string();
                }
            }
            _ => trips.push(h.text.as_string()),
        }
        latched = h.trip_code;
    }
    trips
}

/// Why a run's ratios are not comparable (None: they are): it tripped, or
/// it lost more than [`LOST_SHARE_MAX`] of its `cycles` to the safe state
/// (`safe` periods after start-up) or to misses.
pub(crate) fn refusal(trips: &[String], safe: u64, misses: u64, cycles: u64) -> Option<String> {
    let share = |n: u64| n as f64 / cycles.max(1) as f64;
    if let Some(first) = trips.first() {
        Some(format!("the run tripped ({} trip(s); the first: {first})", trips.len()))
    } else if share(safe) > LOST_SHARE_MAX {
        Some(format!(
            "{:.1} % of the cycles in the safe state (more than {:.0} %)",
            100.0 * share(safe),
            100.0 * LOST_SHARE_MAX
        ))
    } else if share(misses) > LOST_SHARE_MAX {
        Some(format!("{:.1} % of the cycles missed (more than {:.0} %)", 100.0 * share(misses), 100.0 * LOST_SHARE_MAX))
    } else {
        None
    }
}

/// Result of `sea bench core`.
#[derive(Debug, Serialize)]
pub struct CoreBench {
    /// Median over batches of one observer update, ns.
    pub observer_ns: f64,
    /// Median over batches of one DF+DOb controller step, ns.
    pub controller_ns: f64,
    /// Median over batches of observer update + controller step, ns.
    pub observer_plus_controller_ns: f64,
    /// Steps per batch.
    pub steps_per_batch: usize,
    /// Batches.
    pub batches: usize,
}

/// Result of `sea bench dashboard`.
#[derive(Debug, Serialize)]
pub struct DashboardBench {
    /// Terminal size, columns x rows.
    pub size: (u16, u16),
    /// Median time to fold one frame's messages in and draw it (4 s of history), ms.
    pub frame_ms: f64,
    /// Slowest frame, ms.
    pub max_frame_ms: f64,
    /// Frames per second one core could draw at the median.
    pub fps_possible: f64,
}

/// Time the dashboard's frame: one frame's worth of messages (2 kHz / 30 fps)
/// folded into the demo state, then a full draw into an off-screen terminal.
pub fn dashboard(cols: u16, rows: u16, frames: usize) -> anyhow::Result<DashboardBench> {
    use ratatui::backend::TestBackend;
    use sea_core::msg::{CommandMsg, PredictionMsg, StateMsg};
    let mut app = tui::demo::app();
    let mut terminal = ratatui::Terminal::new(TestBackend::new(cols, rows))?;
    let per_frame = 2000 / tui::run::FPS;
    let mut seq = app.seq + 1;
    let mut times = Vec::with_capacity(frames);
    for _ in 0..frames {
        let start = Instant::now();
        for _ in 0..per_frame {
            let f = 0.007 + 0.003 * (seq as f64 * 0.0005 * std::f64::consts::TAU).sin();
            app.on_state(&StateMsg { seq, x: [0.01 + f / 0.14, 0.0, 0.01, 0.0], ..Default::default() });
            app.on_prediction(&PredictionMsg { seq, bandwidth_rad_s: 500.0, ..Default::default() });
            app.on_command(&CommandMsg { seq, u_nm: f, f_des: [f, 0.0, 0.0], ..Default::default() });
            seq += 1;
        }
        terminal.draw(|f| tui::ui::draw(f, &app))?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    let max = times.iter().copied().fold(0.0, f64::max);
    let median = median(times);
    Ok(DashboardBench { size: (cols, rows), frame_ms: median, max_frame_ms: max, fps_possible: 1e3 / median })
}

/// Result of `sea bench sim`.
#[derive(Debug, Serialize)]
pub struct SimBench {
    /// Axes stepped in every cycle.
    pub axes: usize,
    /// Simulated seconds per run.
    pub simulated_s: f64,
    /// Median wall time of one run, s.
    pub wall_s: f64,
    /// Simulated time / median wall time.
    pub realtime_factor: f64,
    /// Simulated time / fastest wall time (least disturbed by other load).
    pub realtime_factor_best: f64,
    /// Median wall time per control sample (plant substeps + sensing + observer + controller), ns.
    pub ns_per_sample: f64,
    /// Plant substeps per sample.
    pub substeps: u32,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A recorded input sequence from a real closed-loop run, so the cores see realistic data.
fn recorded_inputs(config: &Config, n: usize) -> Vec<(State, f64, f64)> {
    let mut h = match Harness::new(config) {
        Ok(h) => h,
        Err(_) => return Vec::new(),
    };
    (0..n)
        .map(|_| {
            let s = h.cycle();
            (
                State { q1_rad: s.q1_rad, dq1_rad_s: s.dq1_rad_s, q2_rad: s.q2_rad, dq2_rad_s: s.dq2_rad_s },
                s.u_nm,
                s.t_s,
            )
        })
        .collect()
}

/// Time the observer update and the controller step.
pub fn core(config: &Config, batches: usize) -> anyhow::Result<CoreBench> {
    let steps = 20_000;
    let inputs = recorded_inputs(config, steps);
    let scenario = Scenario::from_config(&config.scenario);
    let refs: Vec<_> = inputs.iter().map(|(_, _, t)| scenario.sample(*t)).collect();
    let t = config.timing.sample_period_s;
    let mut dob = DisturbanceObserver::new(&config.nominal, t, &config.observer)?;
    let mut ctrl = AnyController::from_config(config)?;
    let est = *dob.estimate();
    let d = est.torques(&config.nominal);
    let (mut o, mut c, mut both) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..batches {
        let start = Instant::now();
        for (x, u, _) in &inputs {
            black_box(dob.update(black_box(x), black_box(*u)).ok());
        }
        o.push(start.elapsed().as_nanos() as f64 / steps as f64);
        let start = Instant::now();
        for ((x, _, _), r) in inputs.iter().zip(&refs) {
            black_box(ctrl.step(&ControlInput { x: *black_box(x), reference: *r, disturbance: Some(d) }).ok());
        }
        c.push(start.elapsed().as_nanos() as f64 / steps as f64);
        let start = Instant::now();
        for ((x, u, _), r) in inputs.iter().zip(&refs) {
            let e = dob.update(black_box(x), black_box(*u)).map(|e| e.torques(&config.nominal)).ok();
            black_box(ctrl.step(&ControlInput { x: *x, reference: *r, disturbance: e }).ok());
        }
        both.push(start.elapsed().as_nanos() as f64 / steps as f64);
    }
    Ok(CoreBench {
        observer_ns: median(o),
        controller_ns: median(c),
        observer_plus_controller_ns: median(both),
        steps_per_batch: steps,
        batches,
    })
}

/// Time whole in-process closed-loop runs of `axes` copies of `config`'s
/// axis, as `sea sim` runs a robot (traces kept, axes over the cores).
pub fn sim(config: &Config, axes: usize, runs: usize) -> anyhow::Result<SimBench> {
    let axis = |i: usize| sea_core::config::Axis { name: format!("a{i}"), config: config.clone() };
    let robot = sea_core::config::Robot { axes: (0..axes.max(1)).map(axis).collect(), declared: true };
    let mut walls = Vec::new();
    let mut samples = 0u64;
    let mut simulated = 0.0;
    for _ in 0..runs {
        let mut h = crate::sim::robot::RobotHarness::new(&robot)?;
        samples = h.samples();
        simulated = samples as f64 * config.timing.sample_period_s;
        let start = Instant::now();
        black_box(h.run());
        walls.push(start.elapsed().as_secs_f64());
    }
    let best = walls.iter().copied().fold(f64::INFINITY, f64::min);
    let wall = median(walls);
    Ok(SimBench {
        axes: robot.axes.len(),
        simulated_s: simulated,
        wall_s: wall,
        realtime_factor: simulated / wall,
        realtime_factor_best: simulated / best,
        ns_per_sample: wall * 1e9 / samples as f64,
        substeps: config.plant.substeps,
    })
}

#[cfg(test)]
mod refusal_tests {
    use super::*;

    #[test]
    fn a_run_that_tripped_or_lost_cycles_gives_no_ratio() {
        assert_eq!(refusal(&[], 100, 100, 10_000), None, "1 % is still comparable");
        assert!(refusal(&["observer silent".into()], 0, 0, 10_000).unwrap().contains("the run tripped"));
        assert!(refusal(&[], 60_878, 0, 61_027).unwrap().starts_with("99.8 % of the cycles in the safe state"));
        assert!(refusal(&[], 0, 101, 10_000).unwrap().contains("missed"));
    }
}
