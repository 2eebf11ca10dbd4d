//! The words of the CiA 402 (IEC 61800-7-201) power drive state machine as
//! they travel: controlword 0x6040 commands, statusword 0x6041 states and
//! the mode of operation 0x6060. Pure: decoding and encoding only. The
//! master's sequencer is drive-io's `ethercat::cia402::Master`, the drive
//! side `ethercat_device::cia402_drive`.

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuswords_round_trip_through_the_standard_masks() {
        for s in State::ALL {
            assert_eq!(State::from_statusword(s.statusword()), s, "{s:?}");
        }
        // Manufacturer bits (warning, target reached, internal limit) do not change the state.
        let enabled = State::OperationEnabled.statusword();
        assert_eq!(State::from_statusword(enabled | 0x0080 | 0x0400 | 0x0800), State::OperationEnabled);
    }

    #[test]
    fn the_controlword_commands_decode_to_themselves() {
        let pairs = [
            (cw::DISABLE_VOLTAGE, Command::DisableVoltage),
            (cw::QUICK_STOP, Command::QuickStop),
            (cw::SHUTDOWN, Command::Shutdown),
            (cw::SWITCH_ON, Command::SwitchOn),
            (cw::ENABLE_OPERATION, Command::EnableOperation),
        ];
        for (word, command) in pairs {
            assert_eq!(Command::from_controlword(word), command, "{word:#06x}");
            assert_eq!(Command::from_controlword(word | cw::FAULT_RESET), command, "bit 7 is an edge, not a command");
        }
    }
}
