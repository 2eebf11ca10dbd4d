//! The CiA 402 (IEC 61800-7-201) power drive state machine as pure code:
//! the drive side ([`Drive`], what a servo drive does with controlword
//! 0x6040 and reports in statusword 0x6041 — the software EtherCAT device
//! runs it) and the master side ([`Master`], the bring-up and fail-safe
//! sequencer drive-io's EtherCAT backend runs). No clock and no I/O: one call
//! per fieldbus cycle.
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

/// The drive side: one step per cycle from the controlword and whether a
/// fault condition is present.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Drive {
    state: State,
    last_controlword: u16,
    /// Quick-stop option code (0x605A): 1-4 end in Switch on disabled, 5-8 stay in Quick stop active.
    quick_stop_option: i16,
}

impl Drive {
    /// A drive that just powered up, with quick-stop option `quick_stop_option` (0x605A).
    pub fn new(quick_stop_option: i16) -> Self {
        Self { state: State::NotReadyToSwitchOn, last_controlword: 0, quick_stop_option }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Torque is applied only in Operation enabled.
    pub fn torque_enabled(&self) -> bool {
        self.state == State::OperationEnabled
    }

    /// One cycle: apply `controlword`; `fault` is a present fault condition.
    /// Returns the statusword to report.
    pub fn step(&mut self, controlword: u16, fault: bool) -> u16 {
        let rising_reset = controlword & cw::FAULT_RESET != 0 && self.last_controlword & cw::FAULT_RESET == 0;
        self.last_controlword = controlword;
        let command = Command::from_controlword(controlword);
        use State::*;
        self.state = match self.state {
            // 13: a fault from any state but Fault/Fault reaction.
            s if fault && !matches!(s, Fault | FaultReactionActive) => FaultReactionActive,
            // 14: the reaction completes in one cycle (torque already off).
            FaultReactionActive => Fault,
            // 15: only a rising edge of bit 7, and only with the fault gone.
            Fault if rising_reset && !fault => SwitchOnDisabled,
            Fault => Fault,
            // 1: initialisation done.
            NotReadyToSwitchOn => SwitchOnDisabled,
            SwitchOnDisabled => match command {
                Command::Shutdown => ReadyToSwitchOn, // 2
                _ => SwitchOnDisabled,
            },
            ReadyToSwitchOn => match command {
                Command::SwitchOn => SwitchedOn, // 3
                // 3 + 4 in one go is allowed by many drives; CiA 402 requires the step.
                Command::DisableVoltage | Command::QuickStop => SwitchOnDisabled, // 7
                _ => ReadyToSwitchOn,
            },
            SwitchedOn => match command {
                Command::EnableOperation => OperationEnabled,                     // 4
                Command::Shutdown => ReadyToSwitchOn,                             // 6
                Command::DisableVoltage | Command::QuickStop => SwitchOnDisabled, // 10
                Command::SwitchOn => SwitchedOn,
            },
            OperationEnabled => match command {
                Command::SwitchOn => SwitchedOn,             // 5
                Command::Shutdown => ReadyToSwitchOn,        // 8
                Command::DisableVoltage => SwitchOnDisabled, // 9
                Command::QuickStop => QuickStopActive,       // 11
                Command::EnableOperation => OperationEnabled,
            },
            QuickStopActive => match command {
                Command::DisableVoltage => SwitchOnDisabled, // 12
                Command::EnableOperation if self.quick_stop_option >= 5 => OperationEnabled, // 16
                // The stop (torque to zero) completes within the cycle: options 0-4 then disable.
                _ if self.quick_stop_option < 5 => SwitchOnDisabled,
                _ => QuickStopActive,
            },
        };
        self.state.statusword()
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

#[cfg(test)]
mod tests {
    use super::*;
    use State::*;

    const ALL: [State; 8] = [
        NotReadyToSwitchOn,
        SwitchOnDisabled,
        ReadyToSwitchOn,
        SwitchedOn,
        OperationEnabled,
        QuickStopActive,
        FaultReactionActive,
        Fault,
    ];

    fn drive_in(state: State, qs_option: i16) -> Drive {
        Drive { state, last_controlword: 0, quick_stop_option: qs_option }
    }

    #[test]
    fn statuswords_round_trip_through_the_standard_masks() {
        for s in ALL {
            assert_eq!(State::from_statusword(s.statusword()), s, "{s:?}");
        }
        // Manufacturer bits (warning, target reached, internal limit) do not change the state.
        assert_eq!(State::from_statusword(OperationEnabled.statusword() | 0x0080 | 0x0400 | 0x0800), OperationEnabled);
    }

    #[test]
    fn every_transition_of_the_standard_table() {
        let cmds = [
            (cw::DISABLE_VOLTAGE, "disable voltage"),
            (cw::QUICK_STOP, "quick stop"),
            (cw::SHUTDOWN, "shutdown"),
            (cw::SWITCH_ON, "switch on"),
            (cw::ENABLE_OPERATION, "enable operation"),
        ];
        // (from, command, quick-stop option, to): the CiA 402 transitions 1-12, 16.
        let table: &[(State, u16, i16, State)] = &[
            (NotReadyToSwitchOn, cw::DISABLE_VOLTAGE, 2, SwitchOnDisabled), // 1
            (SwitchOnDisabled, cw::SHUTDOWN, 2, ReadyToSwitchOn),           // 2
            (SwitchOnDisabled, cw::SWITCH_ON, 2, SwitchOnDisabled),
            (SwitchOnDisabled, cw::ENABLE_OPERATION, 2, SwitchOnDisabled),
            (SwitchOnDisabled, cw::QUICK_STOP, 2, SwitchOnDisabled),
            (SwitchOnDisabled, cw::DISABLE_VOLTAGE, 2, SwitchOnDisabled),
            (ReadyToSwitchOn, cw::SWITCH_ON, 2, SwitchedOn), // 3
            (ReadyToSwitchOn, cw::ENABLE_OPERATION, 2, ReadyToSwitchOn),
            (ReadyToSwitchOn, cw::SHUTDOWN, 2, ReadyToSwitchOn),
            (ReadyToSwitchOn, cw::QUICK_STOP, 2, SwitchOnDisabled), // 7
            (ReadyToSwitchOn, cw::DISABLE_VOLTAGE, 2, SwitchOnDisabled), // 7
            (SwitchedOn, cw::ENABLE_OPERATION, 2, OperationEnabled), // 4
            (SwitchedOn, cw::SHUTDOWN, 2, ReadyToSwitchOn),         // 6
            (SwitchedOn, cw::SWITCH_ON, 2, SwitchedOn),
            (SwitchedOn, cw::QUICK_STOP, 2, SwitchOnDisabled), // 10
            (SwitchedOn, cw::DISABLE_VOLTAGE, 2, SwitchOnDisabled), // 10
            (OperationEnabled, cw::SWITCH_ON, 2, SwitchedOn),  // 5
            (OperationEnabled, cw::SHUTDOWN, 2, ReadyToSwitchOn), // 8
            (OperationEnabled, cw::DISABLE_VOLTAGE, 2, SwitchOnDisabled), // 9
            (OperationEnabled, cw::QUICK_STOP, 2, QuickStopActive), // 11
            (OperationEnabled, cw::ENABLE_OPERATION, 2, OperationEnabled),
            (QuickStopActive, cw::DISABLE_VOLTAGE, 2, SwitchOnDisabled), // 12
            (QuickStopActive, cw::QUICK_STOP, 2, SwitchOnDisabled),      // 12 (stop done, option 1-4)
            (QuickStopActive, cw::QUICK_STOP, 6, QuickStopActive),       // option 5-8 stays
            (QuickStopActive, cw::ENABLE_OPERATION, 6, OperationEnabled), // 16
            (QuickStopActive, cw::DISABLE_VOLTAGE, 6, SwitchOnDisabled), // 12
        ];
        for &(from, c, qs, to) in table {
            let mut d = drive_in(from, qs);
            let sw = d.step(c, false);
            let name = cmds.iter().find(|(v, _)| *v == c).map_or("?", |(_, n)| n);
            assert_eq!(d.state(), to, "{from:?} --{name}--> expected {to:?}");
            assert_eq!(State::from_statusword(sw), to);
        }
        // Torque only in Operation enabled.
        for s in ALL {
            assert_eq!(drive_in(s, 2).torque_enabled(), s == OperationEnabled);
        }
    }

    #[test]
    fn faults_latch_and_reset_only_on_a_rising_edge_with_the_fault_gone() {
        for s in [SwitchOnDisabled, ReadyToSwitchOn, SwitchedOn, OperationEnabled, QuickStopActive] {
            let mut d = drive_in(s, 2);
            d.step(cw::ENABLE_OPERATION, true); // 13
            assert_eq!(d.state(), FaultReactionActive, "from {s:?}");
            d.step(cw::ENABLE_OPERATION, true); // 14
            assert_eq!(d.state(), Fault);
        }
        let mut d = drive_in(Fault, 2);
        // A reset while the fault is present does nothing.
        d.step(cw::FAULT_RESET, true);
        assert_eq!(d.state(), Fault);
        // Holding bit 7 high is no new edge.
        d.step(cw::FAULT_RESET, false);
        assert_eq!(d.state(), Fault, "no edge: bit 7 was already high");
        d.step(0, false);
        assert_eq!(d.state(), Fault, "no automatic reset");
        d.step(cw::FAULT_RESET, false); // 15
        assert_eq!(d.state(), SwitchOnDisabled);
    }

    /// Drive and master together, cycle by cycle.
    fn run(d: &mut Drive, m: &mut Master, cycles: usize, req: Request, fault: bool) -> Result<Output, Cia402Error> {
        let mut sw = d.state().statusword();
        let mut last = None;
        for _ in 0..cycles {
            let o = m.step(sw, req)?;
            sw = d.step(o.controlword, fault);
            last = Some(o);
        }
        Ok(last.expect("at least one cycle"))
    }

    #[test]
    fn the_master_brings_the_drive_up_step_by_step_and_allows_torque_only_when_enabled() {
        let (mut d, mut m) = (Drive::new(2), Master::new(50));
        let on = Request { enable: true, fault_reset: false };
        let mut sw = d.state().statusword();
        let mut states = vec![d.state()];
        let mut allowed_at = None;
        for k in 0..10 {
            let o = m.step(sw, on).unwrap();
            if o.torque_allowed && allowed_at.is_none() {
                allowed_at = Some(k);
                assert_eq!(d.state(), OperationEnabled);
            }
            sw = d.step(o.controlword, false);
            if states.last() != Some(&d.state()) {
                states.push(d.state());
            }
        }
        assert_eq!(states, vec![NotReadyToSwitchOn, SwitchOnDisabled, ReadyToSwitchOn, SwitchedOn, OperationEnabled]);
        assert_eq!(allowed_at, Some(4));
        // Losing the enable: no torque at once, then a quick stop down to Switch on disabled.
        let o = run(&mut d, &mut m, 1, Request { enable: false, fault_reset: false }, false).unwrap();
        assert!(!o.torque_allowed);
        assert_eq!(o.controlword, cw::QUICK_STOP);
        assert_eq!(d.state(), QuickStopActive);
        // The stop completes (option 2: to Switch on disabled), then it rests in
        // Ready to switch on: power stage off, one step from coming back.
        run(&mut d, &mut m, 1, Request { enable: false, fault_reset: false }, false).unwrap();
        assert_eq!(d.state(), SwitchOnDisabled);
        run(&mut d, &mut m, 3, Request { enable: false, fault_reset: false }, false).unwrap();
        assert_eq!(d.state(), ReadyToSwitchOn);
        assert!(!d.torque_enabled());
        // And back up when the enable returns.
        let o = run(&mut d, &mut m, 5, on, false).unwrap();
        assert!(o.torque_allowed);
    }

    #[test]
    fn a_drive_fault_latches_until_an_operator_reset_which_is_one_edge() {
        let (mut d, mut m) = (Drive::new(2), Master::new(50));
        let on = Request { enable: true, fault_reset: false };
        run(&mut d, &mut m, 6, on, false).unwrap();
        let o = run(&mut d, &mut m, 3, on, true).unwrap();
        assert!(o.faulted && !o.torque_allowed);
        // The fault condition clears; without a reset request the drive stays in Fault.
        let o = run(&mut d, &mut m, 20, on, false).unwrap();
        assert!(o.faulted);
        assert_eq!(d.state(), Fault);
        // A held reset request gives exactly one edge.
        let reset = Request { enable: true, fault_reset: true };
        let o = m.step(d.state().statusword(), reset).unwrap();
        assert_eq!(o.controlword, cw::FAULT_RESET);
        d.step(o.controlword, false);
        assert_eq!(d.state(), SwitchOnDisabled);
        let o = run(&mut d, &mut m, 5, reset, false).unwrap();
        assert!(o.torque_allowed, "back up after the reset");
    }

    #[test]
    fn a_drive_that_does_not_follow_times_out() {
        let mut m = Master::new(10);
        let stuck = ReadyToSwitchOn.statusword();
        let on = Request { enable: true, fault_reset: false };
        let mut result = Ok(Output { controlword: 0, torque_allowed: false, faulted: false });
        for _ in 0..12 {
            result = m.step(stuck, on);
            if result.is_err() {
                break;
            }
        }
        assert_eq!(result, Err(Cia402Error::Timeout { state: ReadyToSwitchOn, cycles: 10 }));
    }

    #[test]
    fn controlword_decoding_follows_the_bit_priorities() {
        assert_eq!(Command::from_controlword(0x00), Command::DisableVoltage);
        assert_eq!(Command::from_controlword(0x0D), Command::DisableVoltage, "bit 1 clear wins");
        assert_eq!(Command::from_controlword(0x0B), Command::QuickStop, "bit 2 clear");
        assert_eq!(Command::from_controlword(0x0E), Command::Shutdown);
        assert_eq!(Command::from_controlword(0x07), Command::SwitchOn);
        assert_eq!(Command::from_controlword(0x0F | 0x0100), Command::EnableOperation, "halt bit ignored");
    }
}
