//! Many axes in process: one [`Harness`] per axis (the same stages as one
//! axis: the algorithm stays per axis), all run for the same cycles, so an
//! axis's trace is the one `sea sim` gives for that axis alone. The robot
//! runs as long as its longest axis; each trace ends with its axis's own
//! duration.
//!
//! Until a trip, the axes of a robot do not see each other, so each runs
//! its cycles on its own, the axes spread over the cores. With
//! `supervisor.trip_scope = "all"` the first cycle in which an axis trips
//! on its own is also the cycle in which every other axis still enabled is
//! tripped ([`Trip::OtherAxis`], as the supervisor process does it in the
//! same heartbeat round), and nothing couples them after it (every axis is
//! latched). So those axes run again from the start with that trip set for
//! that cycle: the same traces as stepping every axis cycle by cycle
//! (a test checks it), at twice the cost only for a run that trips.

use sea_core::config::{Robot, TripScope};
use supervisor::Trip;

use crate::sim::harness::{Harness, HarnessError, Sample};
use crate::sim::run::{summarised, Run};

/// The closed loops of every axis of a robot.
#[derive(Debug, Clone)]
pub struct RobotHarness {
    axes: Vec<(String, Harness)>,
    scope: TripScope,
}

impl RobotHarness {
    /// One loop per axis, everything at rest.
    pub fn new(robot: &Robot) -> Result<Self, HarnessError> {
        let axes = robot
            .axes
            .iter()
            .map(|a| {
                let h = if robot.declared { Harness::for_axis(&a.config, &a.name) } else { Harness::new(&a.config) };
                Ok((a.name.clone(), h?))
            })
            .collect::<Result<_, HarnessError>>()?;
        let scope = robot.axes.first().map_or(TripScope::All, |a| a.config.supervisor.trip_scope);
        Ok(Self { axes, scope })
    }

    /// Number of axes.
    pub fn len(&self) -> usize {
        self.axes.len()
    }

    /// Whether there are none (never, for a loaded robot).
    pub fn is_empty(&self) -> bool {
        self.axes.is_empty()
    }

    /// Cycles of a run: those of the longest axis.
    pub fn samples(&self) -> u64 {
        self.axes.iter().map(|(_, h)| h.samples()).max().unwrap_or(0)
    }

    /// Run [`Self::samples`] cycles: each axis's trace, as long as that
    /// axis's own run. Once per harness (build a new one for another run).
    pub fn run(&mut self) -> Vec<Vec<Sample>> {
        let n = self.samples();
        let start = (self.scope == TripScope::All && self.axes.len() > 1).then(|| self.axes.clone());
        let mut traces = run_each(&mut self.axes, n);
        let Some(start) = start else { return traces };
        // The first cycle with an axis's own trip, and the first such axis.
        let first = self.axes.iter().enumerate().filter_map(|(i, (_, h))| Some((h.own_trip_seq()?, i))).min();
        let Some((k, first)) = first else { return traces };
        let trip = Trip::OtherAxis { axis: supervisor::axis_label(&self.axes[first].0) };
        let again: Vec<usize> =
            (0..self.axes.len()).filter(|&i| self.axes[i].1.own_trip_seq().is_none_or(|s| s > k)).collect();
        let mut rerun: Vec<(String, Harness)> = again.iter().map(|&i| start[i].clone()).collect();
        rerun.iter_mut().for_each(|(_, h)| h.spread_trip_at(k, trip));
        let retraced = run_each(&mut rerun, n);
        for ((i, axis), trace) in again.into_iter().zip(rerun).zip(retraced) {
            self.axes[i] = axis;
            traces[i] = trace;
        }
        traces
    }
}

/// Run `n` cycles of every axis, the axes spread over the cores (each axis
/// on one thread, in order): each axis's trace, as long as its own run.
fn run_each(axes: &mut [(String, Harness)], n: u64) -> Vec<Vec<Sample>> {
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).min(axes.len()).max(1);
    if threads == 1 {
        return axes.iter_mut().map(|(_, h)| run_axis(h, n)).collect();
    }
    let per_thread = axes.len().div_ceil(threads);
    std::thread::scope(|scope| {
        let workers: Vec<_> = axes
            .chunks_mut(per_thread)
            .map(|chunk| scope.spawn(move || chunk.iter_mut().map(|(_, h)| run_axis(h, n)).collect::<Vec<_>>()))
            .collect();
        workers.into_iter().flat_map(|w| w.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).collect()
    })
}

/// `n` cycles of one axis; the trace keeps the first [`Harness::samples`].
fn run_axis(h: &mut Harness, n: u64) -> Vec<Sample> {
    let keep = h.samples().min(n);
    let trace = (0..keep).map(|_| h.cycle()).collect();
    for _ in keep..n {
        h.cycle();
    }
    trace
}

/// Run every axis of `robot` in the same cycles: each axis's name and run.
pub fn run_robot(robot: &Robot) -> anyhow::Result<Vec<(String, Run)>> {
    let mut h = RobotHarness::new(robot)?;
    let traces = h.run();
    Ok(robot
        .axes
        .iter()
        .zip(h.axes.iter())
        .zip(traces)
        .map(|((axis, (_, harness)), trace)| (axis.name.clone(), summarised(&axis.config, harness, trace)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The knee's torque limit is below what the 7 + 3 sin mN m reference needs.
    fn robot(scope: &str) -> Robot {
        let text = format!(
            r#"
[scenario]
name = "sine-5hz"
duration_s = 0.3
[supervisor]
trip_scope = "{scope}"
[[axis]]
name = "hip"
[[axis]]
name = "knee"
[axis.controller]
kind = "pid"
[axis.supervisor]
torque_max_nm = 0.004
[[axis]]
name = "ankle"
[axis.plant.model]
m2_kgm2 = 6.0e-6
"#
        );
        Robot::load(Some(&text), &[]).unwrap()
    }

    fn alone(robot: &Robot, i: usize) -> Vec<Sample> {
        Harness::new(&robot.axes[i].config).unwrap().run()
    }

    #[test]
    fn with_trip_scope_all_every_axis_trips_in_the_cycle_of_the_first_own_trip() {
        let robot = robot("all");
        let mut h = RobotHarness::new(&robot).unwrap();
        let traces = h.run();
        let k = h.axes[1].1.own_trip_seq().expect("the knee trips");
        assert!(k > 10, "the knee trips at cycle {k}, not at once");
        for (i, ((name, axis), trace)) in h.axes.iter().zip(&traces).enumerate() {
            let first_off = trace.iter().position(|s| s.tripped).map(|p| p as u64);
            assert_eq!(first_off, Some(k), "{name}");
            assert!(trace[k as usize..].iter().all(|s| s.tripped), "{name} stays tripped");
            let (at, trip) = axis.trip().unwrap();
            assert_eq!(at, k as f64 * robot.axes[i].config.timing.sample_period_s);
            if name == "knee" {
                assert_eq!(trip.code(), 2, "the knee's own torque trip");
            } else {
                assert_eq!(trip, Trip::OtherAxis { axis: "knee" }, "{name}");
                assert_eq!(axis.own_trip_seq(), None, "{name}");
                // Until the knee's trip the axis ran as it does alone.
                assert_eq!(trace[..k as usize], alone(&robot, i)[..k as usize], "{name} before the trip");
            }
        }
    }

    #[test]
    fn with_trip_scope_axis_the_other_axes_run_as_they_do_alone() {
        let robot = robot("axis");
        let mut h = RobotHarness::new(&robot).unwrap();
        let traces = h.run();
        assert!(h.axes[1].1.own_trip_seq().is_some(), "the knee trips");
        for i in [0, 2] {
            assert_eq!(h.axes[i].1.trip(), None, "{}", h.axes[i].0);
            assert_eq!(traces[i], alone(&robot, i), "{}", h.axes[i].0);
        }
    }
}
