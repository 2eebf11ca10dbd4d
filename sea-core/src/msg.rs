//! The message contract between the processes: fixed-size `#[repr(C)]`
//! structs sent zero-copy over iceoryx2. Every message carries the cycle
//! `seq` it belongs to and a monotonic timestamp `t_ns` (CLOCK_MONOTONIC, ns)
//! so every stage can tell fresh from stale and latency can be measured per hop.
//!
//! The iceoryx2 type names carry [`CONTRACT_VERSION`]: a binary built against
//! another layout is refused when it opens a service (`IncompatibleTypes`).
//! The sizes are checked at compile time.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::model::DisturbanceTorques;
use crate::{Estimate, ForceRef, NominalModel, State};

/// Version of the message layouts; part of every iceoryx2 type name.
pub const CONTRACT_VERSION: u32 = 1;

/// `truth` is valid (simulated plant).
pub const STATE_FLAG_TRUTH: u32 = 1;
/// The last period ran on the fallback (the command was late or missing).
pub const STATE_FLAG_FALLBACK: u32 = 2;
/// The drive is in its safe state (zero torque).
pub const STATE_FLAG_SAFE: u32 = 4;

/// drive-io → everyone: the sampled state of cycle `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::State.v1")]
#[repr(C)]
pub struct StateMsg {
    /// Cycle number k.
    pub seq: u64,
    /// Sample instant, monotonic ns.
    pub t_ns: u64,
    /// Measured `[q1, q1', q2, q2']`, rad and rad/s.
    pub x: [f64; 4],
    /// Torque applied over the last period (k-1 to k), N m.
    pub u_applied_nm: f64,
    /// Simulated truth `[q1, q1', q2, q2', F_spring, F_ext]` (valid with [`STATE_FLAG_TRUTH`]).
    pub truth: [f64; 6],
    /// `STATE_FLAG_*` bits.
    pub flags: u32,
    /// Deadline misses so far.
    pub misses: u32,
}

/// observer → controller: the disturbance estimate of cycle `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Estimate.v1")]
#[repr(C)]
pub struct EstimateMsg {
    /// Cycle number k (of the state it was computed from).
    pub seq: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// `dis^` per channel.
    pub dis: [f64; 4],
    /// `dis^'` per channel.
    pub dis_dot: [f64; 4],
    /// `dis^''` per channel.
    pub dis_ddot: [f64; 4],
    /// Bandwidth in effect, rad/s.
    pub bandwidth_rad_s: f64,
    /// 1 if the estimate is valid (the observer accepted its inputs).
    pub valid: u32,
    /// Padding.
    pub reserved: u32,
}

/// controller → drive-io: the torque command of cycle `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Command.v1")]
#[repr(C)]
pub struct CommandMsg {
    /// Cycle number k it answers.
    pub seq: u64,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// Torque command, N m.
    pub u_nm: f64,
    /// Flat output y, rad.
    pub y_rad: f64,
    /// `F_des, F_des', F_des''` used.
    pub f_des: [f64; 3],
    /// Reference state.
    pub x_ref: [f64; 4],
    /// 1 when clipped at the output limit.
    pub saturated: u32,
    /// 1 when the controller refused its input (u is then 0).
    pub fault: u32,
}

/// Parameter request (tui → observer, controller); applied between cycles.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Params.v1")]
#[repr(C)]
pub struct ParamsMsg {
    /// Request number (increasing); 0 = none.
    pub request_id: u64,
    /// Request instant, monotonic ns.
    pub t_ns: u64,
    /// DOb bandwidth g, rad/s.
    pub dob_bandwidth_rad_s: f64,
    /// Closed-loop poles, rad/s.
    pub poles_rad_s: [f64; 4],
}

/// Status of one process, published about ten times per second.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("sea::Status.v1")]
#[repr(C)]
pub struct StatusMsg {
    /// Which process ([`Role`] as u32).
    pub role: u32,
    /// OS process id.
    pub pid: u32,
    /// Publish instant, monotonic ns.
    pub t_ns: u64,
    /// Cycles handled.
    pub cycles: u64,
    /// Deadline misses (drive-io) or inputs that came too late (others).
    pub misses: u64,
    /// Latency of this stage, ns: median, p99, p99.9 and maximum since start.
    pub latency_ns: [u64; 4],
    /// CPU time used so far, ns.
    pub cpu_ns: u64,
}

/// The processes of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum Role {
    /// The cycle owner.
    DriveIo = 1,
    /// The disturbance observer.
    Observer = 2,
    /// The force controller.
    Controller = 3,
    /// The safety supervisor.
    Supervisor = 4,
    /// The dashboard.
    Tui = 5,
}

impl Role {
    /// The process name.
    pub fn name(self) -> &'static str {
        match self {
            Role::DriveIo => "drive-io",
            Role::Observer => "observer",
            Role::Controller => "controller",
            Role::Supervisor => "supervisor",
            Role::Tui => "tui",
        }
    }
}

const _: () = assert!(std::mem::size_of::<StateMsg>() == 8 * 2 + 8 * 4 + 8 + 8 * 6 + 4 * 2);
const _: () = assert!(std::mem::size_of::<EstimateMsg>() == 8 * 2 + 8 * 12 + 8 + 4 * 2);
const _: () = assert!(std::mem::size_of::<CommandMsg>() == 8 * 4 + 8 * 3 + 8 * 4 + 4 * 2);
const _: () = assert!(std::mem::size_of::<ParamsMsg>() == 8 * 3 + 8 * 4);
const _: () = assert!(std::mem::size_of::<StatusMsg>() == 4 * 2 + 8 * 3 + 8 * 4 + 8);

impl StateMsg {
    /// The measured state.
    pub fn state(&self) -> State {
        State { q1_rad: self.x[0], dq1_rad_s: self.x[1], q2_rad: self.x[2], dq2_rad_s: self.x[3] }
    }
}

impl EstimateMsg {
    /// The estimate, if valid.
    pub fn estimate(&self) -> Option<Estimate> {
        (self.valid != 0).then(|| Estimate {
            dis: self.dis.into(),
            dis_dot: self.dis_dot.into(),
            dis_ddot: self.dis_ddot.into(),
        })
    }

    /// Disturbance torques with the nominal inertias, if valid.
    pub fn torques(&self, model: &NominalModel) -> Option<DisturbanceTorques> {
        self.estimate().map(|e| e.torques(model))
    }
}

impl CommandMsg {
    /// The force reference the command was computed for.
    pub fn reference(&self) -> ForceRef {
        ForceRef { f_nm: self.f_des[0], df_nm_s: self.f_des[1], ddf_nm_s2: self.f_des[2] }
    }
}
