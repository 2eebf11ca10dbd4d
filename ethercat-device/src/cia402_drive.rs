//! The drive side of the CiA 402 (IEC 61800-7-201) state machine: what a
//! servo drive does with controlword 0x6040 and reports in statusword
//! 0x6041 (the words are `ethercat_wire::cia402`'s). Pure code, one step per
//! fieldbus cycle. The tests run it against drive-io's master
//! (`drive_io::ethercat::cia402::Master`, a dev-dependency).
//!
//! Rules: a fault is reset only on a rising edge of controlword bit 7, and
//! only with the fault condition gone.

use ethercat_wire::cia402::{cw, Command, State};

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

#[cfg(test)]
mod tests {
    use super::*;
    use drive_io::ethercat::cia402::{Cia402Error, Master, Output, Request};
    use State::*;

    fn drive_in(state: State, qs_option: i16) -> Drive {
        Drive { state, last_controlword: 0, quick_stop_option: qs_option }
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
        for s in State::ALL {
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
