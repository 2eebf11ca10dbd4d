//! One cycle of drive-io on the simulated plant, the same in the process
//! and in the in-process harness: sample x(k) and publish it, then finish
//! the period with the command of cycle k (or the fallback).

use sea_core::msg::{StateMsg, STATE_FLAG_FALLBACK, STATE_FLAG_SAFE, STATE_FLAG_TRUTH};
use sea_core::Config;

use crate::{Applied, SimPlant};

/// How a period ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Finish {
    /// The command of this cycle arrived after `fraction` of the period (0 = at once).
    Command {
        /// Torque, N m.
        u_nm: f64,
        /// Elapsed fraction of the period at arrival.
        fraction: f64,
    },
    /// No command in time: hold the last one for `hold_cycles`, then zero torque.
    Missed,
    /// Safe state: zero torque.
    Safe,
}

/// drive-io's cycle logic around the simulated plant.
#[derive(Debug, Clone)]
pub struct DriveStage {
    plant: SimPlant,
    hold_cycles: u32,
    seq: u64,
    u_applied_nm: f64,
    last_command_nm: f64,
    held: u32,
    misses: u32,
    flags: u32,
}

impl DriveStage {
    /// A plant at rest at cycle 0.
    pub fn new(config: &Config) -> Self {
        Self {
            plant: SimPlant::new(&config.plant, config.timing.sample_period_s),
            hold_cycles: config.drive.hold_cycles,
            seq: 0,
            u_applied_nm: 0.0,
            last_command_nm: 0.0,
            held: 0,
            misses: 0,
            flags: 0,
        }
    }

    /// The cycle about to be sampled.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// Deadline misses so far.
    pub fn misses(&self) -> u32 {
        self.misses
    }

    /// Sample x(k) (and the simulated truth) at monotonic time `t_ns`.
    pub fn sample(&mut self, t_ns: u64) -> StateMsg {
        let truth = self.plant.true_state();
        let f_spring = self.plant.spring_torque_nm();
        let f_ext = self.plant.contact_torque_nm();
        let x = self.plant.measure();
        StateMsg {
            seq: self.seq,
            t_ns,
            x: [x.q1_rad, x.dq1_rad_s, x.q2_rad, x.dq2_rad_s],
            u_applied_nm: self.u_applied_nm,
            truth: [truth.q1_rad, truth.dq1_rad_s, truth.q2_rad, truth.dq2_rad_s, f_spring, f_ext],
            flags: self.flags | STATE_FLAG_TRUTH,
            misses: self.misses,
        }
    }

    /// End cycle k: integrate the plant over the period and move to k+1.
    pub fn finish(&mut self, how: Finish) -> Applied {
        self.flags = 0;
        let applied = match how {
            Finish::Command { u_nm, fraction } => {
                self.held = 0;
                // The previous command stays on until the new one arrives.
                let applied = self.plant.step_split(self.last_command_nm, u_nm, fraction);
                self.last_command_nm = u_nm;
                applied
            }
            Finish::Missed => {
                self.misses = self.misses.saturating_add(1);
                self.held = self.held.saturating_add(1);
                self.flags |= STATE_FLAG_FALLBACK;
                let u = if self.held <= self.hold_cycles { self.last_command_nm } else { 0.0 };
                if self.held > self.hold_cycles {
                    self.flags |= STATE_FLAG_SAFE;
                }
                self.plant.step(u)
            }
            Finish::Safe => {
                self.flags |= STATE_FLAG_SAFE;
                self.last_command_nm = 0.0;
                self.plant.step(0.0)
            }
        };
        self.u_applied_nm = applied.u_nm;
        self.seq += 1;
        applied
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missed_commands_hold_then_drop_to_zero() {
        let c = Config::default();
        let mut d = DriveStage::new(&c);
        d.sample(0);
        d.finish(Finish::Command { u_nm: 0.004, fraction: 0.0 });
        for i in 1..=c.drive.hold_cycles {
            let s = d.sample(0);
            assert_eq!(s.u_applied_nm, 0.004, "cycle {i}");
            d.finish(Finish::Missed);
        }
        assert_eq!(d.sample(0).u_applied_nm, 0.004);
        d.finish(Finish::Missed);
        let s = d.sample(0);
        assert_eq!(s.u_applied_nm, 0.0);
        assert!(s.flags & STATE_FLAG_SAFE != 0 && s.flags & STATE_FLAG_FALLBACK != 0);
        assert_eq!(d.misses(), c.drive.hold_cycles + 1);
    }
}
