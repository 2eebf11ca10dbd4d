//! `[supervisor]`: the safety limits the supervisor's rules check every
//! cycle, its staleness and lease, and the budgets of the processes it watches.

use serde::{Deserialize, Serialize};

use super::checks::{check, finite_ordered, positive};
use crate::ConfigError;

/// The largest value of each `supervisor.*_cycles` key (and of `miss_streak_max`), cycles.
const CYCLES_MAX: u32 = 10_000;

/// What the supervisor does when the observer is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObserverLoss {
    /// Trip (safe state until an operator reset).
    Trip,
    /// Let the controller continue without disturbance compensation (flagged).
    Continue,
}

/// What a limit violation on one axis of a robot puts in the safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TripScope {
    /// Only the axis that violated its limit; the others go on.
    Axis,
    /// Every axis (the robot stops as one).
    All,
}

/// When a realtime stack enables torque after start-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arm {
    /// On its own, once every role has kept its deadlines for `arm_cycles`
    /// in a row (and again after every reset).
    Auto,
    /// Only after an operator reset (`sea reset`), then as `auto`.
    OnReset,
}

/// Safety limits the supervisor rules check every cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Check the limits at all (off only for idealised verification runs).
    pub enabled: bool,
    /// Largest allowed |torque command|, N m.
    pub torque_max_nm: f64,
    /// Largest allowed |q1 - q2| (measured), rad.
    pub deflection_max_rad: f64,
    /// Largest allowed |q2'| (measured), rad/s.
    pub link_speed_max_rad_s: f64,
    /// Lowest allowed link angle, rad.
    pub link_position_min_rad: f64,
    /// Highest allowed link angle, rad.
    pub link_position_max_rad: f64,
    /// Largest plausible |d1^| or |d2^|, N m.
    pub disturbance_max_nm: f64,
    /// A process whose newest message is this many cycles old is flagged stale
    /// (detection; it trips only beyond its budget).
    pub stale_cycles: u32,
    /// Each heartbeat that enables torque leases it for this many cycles
    /// after its own: drive-io goes to the safe state when the lease runs out.
    pub lease_cycles: u32,
    /// drive-io silent (by the wall clock) for more than this many cycles trips.
    pub drive_io_budget_cycles: u32,
    /// The observer silent for more than this many cycles trips (or, with
    /// `observer_loss = "continue"`, is flagged degraded). The controller
    /// covers it meanwhile; the controller itself trips beyond
    /// `drive.command_budget_cycles`, the budget drive-io covers it for.
    pub observer_budget_cycles: u32,
    /// This many drive-io deadline misses in a row trip.
    pub miss_streak_max: u32,
    /// Reaction to a lost observer.
    pub observer_loss: ObserverLoss,
    /// A robot's limit trip on one axis: that axis or every axis in the safe
    /// state (the robot's key: an axis cannot set it). A dead or hung process
    /// stops every axis whatever it says.
    pub trip_scope: TripScope,
    /// When torque is enabled after start-up: `auto` or `on_reset`.
    pub arm: Arm,
    /// Arming: torque is enabled once every role has kept its deadlines for
    /// this many cycles in a row (after start-up and after each reset). A
    /// stall meanwhile restarts the count; it is reported, not latched.
    pub arm_cycles: u32,
}

impl SupervisorConfig {
    /// Check the `supervisor.*` keys: limits finite and > 0, the link range
    /// ordered, every cycle count in 1..=10000.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("supervisor.torque_max_nm", self.torque_max_nm)?;
        positive("supervisor.deflection_max_rad", self.deflection_max_rad)?;
        positive("supervisor.link_speed_max_rad_s", self.link_speed_max_rad_s)?;
        finite_ordered(
            "supervisor.link_position_min_rad",
            self.link_position_min_rad,
            "supervisor.link_position_max_rad",
            self.link_position_max_rad,
        )?;
        positive("supervisor.disturbance_max_nm", self.disturbance_max_nm)?;
        for (key, v) in [
            ("supervisor.stale_cycles", self.stale_cycles),
            ("supervisor.lease_cycles", self.lease_cycles),
            ("supervisor.drive_io_budget_cycles", self.drive_io_budget_cycles),
            ("supervisor.observer_budget_cycles", self.observer_budget_cycles),
            ("supervisor.miss_streak_max", self.miss_streak_max),
            ("supervisor.arm_cycles", self.arm_cycles),
        ] {
            check(key, f64::from(v), (1..=CYCLES_MAX).contains(&v), &format!("an integer in 1..={CYCLES_MAX}"))?;
        }
        Ok(())
    }
}
