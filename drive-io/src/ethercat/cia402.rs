//! The master side of the CiA 402 (IEC 61800-7-201) power drive state
//! machine as pure code: [`Master`], the bring-up and fail-safe sequencer
//! drive-io's EtherCAT backend runs, which picks each cycle's controlword
//! from the statusword. The words themselves (controlword 0x6040 commands,
//! statusword 0x6041 states) are `ethercat_wire::cia402`, shared with the
//! drive side (`ethercat_device::cia402_drive`). No clock and no I/O: one
//! call per fieldbus cycle.
//!
//! Rules: a fault is reset only on a rising edge of controlword bit 7, and
//! only when the master is asked to (never automatically); losing the enable
//! means zero torque and a quick stop; every bring-up step has a timeout in
//! cycles.

use ethercat_wire::cia402::{cw, State};
use thiserror::Error;

/// Why the master gave up on the drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum Cia402Error {
    /// A bring-up step did not reach its next state in time.
    #[error("CiA 402 bring-up stuck in {state:?} for {cycles} cycles")]
    Timeout {
        /// The state it stayed in.
        state: State,
        /// Cycles waited.
        cycles: u32,
    },
}

/// What the master wants this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    /// Torque is wanted (a fresh command and a fresh enable).
    pub enable: bool,
    /// The operator asked for a fault reset (acted on once, as one rising edge).
    pub fault_reset: bool,
}

/// The master side: the controlword of each cycle from the statusword.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Master {
    timeout_cycles: u32,
    stuck: u32,
    last_state: Option<State>,
    reset_sent: bool,
}

/// The master's output of one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Output {
    /// Controlword to send.
    pub controlword: u16,
    /// The target torque may be non-zero (the drive reports Operation enabled and torque is wanted).
    pub torque_allowed: bool,
    /// The drive is in Fault (latched; only an operator fault reset clears it).
    pub faulted: bool,
}

impl Master {
    /// A master giving each bring-up step `timeout_cycles` cycles.
    pub fn new(timeout_cycles: u32) -> Self {
        Self { timeout_cycles, stuck: 0, last_state: None, reset_sent: false }
    }

    /// One cycle.
    pub fn step(&mut self, statusword: u16, request: Request) -> Result<Output, Cia402Error> {
        use State::*;
        let state = State::from_statusword(statusword);
        self.stuck = if self.last_state == Some(state) { self.stuck.saturating_add(1) } else { 0 };
        self.last_state = Some(state);
        let out = |controlword, torque_allowed, faulted| Output { controlword, torque_allowed, faulted };
        match state {
            Fault | FaultReactionActive => {
                // One rising edge per request: bit 7 high for one cycle, low otherwise.
                let edge = request.fault_reset && !self.reset_sent && state == Fault;
                self.reset_sent = edge;
                return Ok(out(if edge { cw::FAULT_RESET } else { cw::DISABLE_VOLTAGE }, false, true));
            }
            _ => self.reset_sent = false,
        }
        if !request.enable {
            // Zero torque, then a quick stop out of Operation enabled; otherwise
            // rest in Ready to switch on (power stage off).
            let controlword = match state {
                OperationEnabled | QuickStopActive => cw::QUICK_STOP,
                _ => cw::SHUTDOWN,
            };
            return Ok(out(controlword, false, false));
        }
        let (controlword, target) = match state {
            NotReadyToSwitchOn | SwitchOnDisabled => (cw::SHUTDOWN, false),
            ReadyToSwitchOn => (cw::SWITCH_ON, false),
            SwitchedOn => (cw::ENABLE_OPERATION, false),
            OperationEnabled => (cw::ENABLE_OPERATION, true),
            // Leave quick stop through Switch on disabled.
            QuickStopActive => (cw::DISABLE_VOLTAGE, false),
            // Handled above; kept total.
            Fault | FaultReactionActive => (cw::DISABLE_VOLTAGE, false),
        };
        if !target && self.stuck >= self.timeout_cycles {
            return Err(Cia402Error::Timeout { state, cycles: self.stuck });
        }
        Ok(out(controlword, target, false))
    }
}
