//! The CiA 402 (IEC 61800-7-201) power drive state machine as pure code:
//! the words both sides share (controlword 0x6040 commands, statusword
//! 0x6041 states) and the master side ([`Master`], the bring-up and
//! fail-safe sequencer drive-io's EtherCAT backend runs; the drive side is
//! `ethercat_device::cia402_drive`). No clock and no I/O: one call per
//! fieldbus cycle.
//!
//! Rules: a fault is reset only on a rising edge of controlword bit 7, and
//! only when the master is asked to (never automatically); losing the enable
//! means zero torque and a quick stop; every bring-up step has a timeout in
//! cycles.

use thiserror::Error;

/// Modes of operation (0x6060): cyclic synchronous torque.
pub const MODE_CST: i8 = 10;

/// Controlword (0x6040) commands.
pub mod cw {
    /// Disable voltage (bit 1 clear).
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop (bit 1 set, bit 2 clear).
    pub const QUICK_STOP: u16 = 0x0002;
    /// Shutdown: to Ready to switch on.
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on (also Disable operation from Operation enabled).
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation (Switch on + enable).
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Fault reset (acts on the rising edge of this bit).
    pub const FAULT_RESET: u16 = 0x0080;
}

/// The states of the CiA 402 state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    /// Not ready to switch on (initialising).
    NotReadyToSwitchOn,
    /// Switch on disabled.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on (power stage on, no torque).
    SwitchedOn,
    /// Operation enabled (torque follows the target).
    OperationEnabled,
    /// Quick stop active (stopping).
    QuickStopActive,
    /// Fault reaction active.
    FaultReactionActive,
    /// Fault (latched until a fault reset).
    Fault,
}

impl State {
    /// Every state, in the order of the standard's state diagram.
    pub const ALL: [State; 8] = [
        State::NotReadyToSwitchOn,
        State::SwitchOnDisabled,
        State::ReadyToSwitchOn,
        State::SwitchedOn,
        State::OperationEnabled,
        State::QuickStopActive,
        State::FaultReactionActive,
        State::Fault,
    ];

    /// Decode a statusword (0x6041) with the standard masks.
    pub fn from_statusword(sw: u16) -> State {
        match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => State::NotReadyToSwitchOn,
            (0x40, _) => State::SwitchOnDisabled,
            (0x0F, _) => State::FaultReactionActive,
            (0x08, _) => State::Fault,
            (_, 0x21) => State::ReadyToSwitchOn,
            (_, 0x23) => State::SwitchedOn,
            (_, 0x27) => State::OperationEnabled,
            (_, 0x07) => State::QuickStopActive,
            // Any other pattern is not a valid state: treat as not ready.
            _ => State::NotReadyToSwitchOn,
        }
    }

    /// The statusword a drive reports in this state (bit 4 voltage enabled, bit 5 quick stop inactive, bit 9 remote).
    pub fn statusword(self) -> u16 {
        const REMOTE: u16 = 0x0200;
        REMOTE
            | match self {
                State::NotReadyToSwitchOn => 0x0000,
                State::SwitchOnDisabled => 0x0040,
                State::ReadyToSwitchOn => 0x0021,
                State::SwitchedOn => 0x0033,
                State::OperationEnabled => 0x0037,
                State::QuickStopActive => 0x0017,
                State::FaultReactionActive => 0x001F,
                State::Fault => 0x0008,
            }
    }
}

/// A decoded controlword command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Bit 1 clear.
    DisableVoltage,
    /// Bit 1 set, bit 2 clear.
    QuickStop,
    /// 0bxxxx_x110.
    Shutdown,
    /// 0bxxxx_0111 (Disable operation in Operation enabled).
    SwitchOn,
    /// 0bxxxx_1111.
    EnableOperation,
}

impl Command {
    /// Decode the low command bits (bit 7 is handled as an edge separately).
    pub fn from_controlword(c: u16) -> Command {
        if c & 0x02 == 0 {
            Command::DisableVoltage
        } else if c & 0x04 == 0 {
            Command::QuickStop
        } else if c & 0x01 == 0 {
            Command::Shutdown
        } else if c & 0x08 == 0 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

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
