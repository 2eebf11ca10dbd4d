//! Many axes in process: one [`Harness`] per axis (the same stages as one
//! axis: the algorithm stays per axis), all stepped in the same cycle, so an
//! axis's trace is the one `sea sim` gives for that axis alone. The robot
//! runs as long as its longest axis; each trace ends with its axis's own
//! duration.

use sea_core::config::Robot;

use crate::harness::{Harness, HarnessError, Sample};
use crate::run::{summarised, Run};

/// The closed loops of every axis of a robot.
#[derive(Debug, Clone)]
pub struct RobotHarness {
    axes: Vec<(String, Harness)>,
}

impl RobotHarness {
    /// One loop per axis, everything at rest.
    pub fn new(robot: &Robot) -> Result<Self, HarnessError> {
        let axes = robot
            .axes
            .iter()
            .map(|a| Ok((a.name.clone(), Harness::new(&a.config)?)))
            .collect::<Result<_, HarnessError>>()?;
        Ok(Self { axes })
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

    /// One cycle of every axis, its samples into `out` (one per axis, in order; no allocation).
    pub fn cycle_into(&mut self, out: &mut [Sample]) {
        for ((_, h), s) in self.axes.iter_mut().zip(out.iter_mut()) {
            *s = h.cycle();
        }
    }

    /// Run [`Self::samples`] cycles: each axis's trace, as long as that axis's own run.
    pub fn run(&mut self) -> Vec<Vec<Sample>> {
        let n = self.samples() as usize;
        let lengths: Vec<usize> = self.axes.iter().map(|(_, h)| h.samples() as usize).collect();
        let mut traces: Vec<Vec<Sample>> = lengths.iter().map(|&l| Vec::with_capacity(l)).collect();
        let mut cycle = vec![Sample::default(); self.axes.len()];
        for _ in 0..n {
            self.cycle_into(&mut cycle);
            for ((t, s), &l) in traces.iter_mut().zip(&cycle).zip(&lengths) {
                if t.len() < l {
                    t.push(*s);
                }
            }
        }
        traces
    }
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
