//! The EtherCAT drive as drive-io's [`Actuator`]: each cycle's sample is
//! the fieldbus exchange (the outputs decided in the previous cycle go out,
//! the inputs the drive latched come back), scaled to SI with the config;
//! `apply` steps the CiA 402 master and sets the next outputs.
//!
//! Timing: the torque decided from the state of cycle k travels in the
//! exchange of cycle k+1 and acts from the drive's next SYNC0, one period
//! later than with the simulated plant (which applies it on arrival).

use std::cell::{RefCell, RefMut};
use std::rc::Rc;

use sea_core::config::EthercatConfig;
use sea_core::filter::FilteredDifference;
use sea_core::msg::{STATE_FLAG_BUS_FAULT, STATE_FLAG_DRIVE_FAULT, STATE_FLAG_SAFE};
use sea_core::State;

use super::bus::{Bus, ExchangeFault};
use super::cia402::{Cia402Error, Master, Request};
use crate::stage::{Actuator, Sample};
use ethercat_wire::cia402;
use ethercat_wire::link::Transport;
use ethercat_wire::objects::{Inputs, Outputs};
use plant::Applied;

const TAU: f64 = 2.0 * std::f64::consts::PI;

/// Counts, velocity units and per mille to SI and back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scaling {
    /// rad per motor count.
    pub motor_rad_per_count: f64,
    /// rad/s per velocity unit.
    pub rad_s_per_velocity_unit: f64,
    /// rad per link count.
    pub link_rad_per_count: f64,
    /// N m per mille of the rated torque.
    pub nm_per_permille: f64,
    /// Largest |target torque|, per mille.
    pub max_permille: f64,
}

impl Scaling {
    /// The scaling `config` describes.
    pub fn new(config: &EthercatConfig) -> Self {
        Self {
            motor_rad_per_count: TAU / config.motor_counts_per_rev,
            rad_s_per_velocity_unit: 1.0 / config.velocity_units_per_rad_s,
            link_rad_per_count: TAU / config.link_counts_per_rev,
            nm_per_permille: config.rated_torque_nm / 1000.0,
            max_permille: f64::from(config.max_torque_permille),
        }
    }

    /// Target torque for `u_nm` (rounded, clamped to the max torque; non-finite = 0).
    pub fn target_permille(&self, u_nm: f64) -> i16 {
        let p = u_nm / self.nm_per_permille;
        if p.is_finite() {
            p.round().clamp(-self.max_permille, self.max_permille) as i16
        } else {
            0
        }
    }
}

/// The bus of a segment shared by its drives' actuators (one per axis, in
/// the order of the line): the first drive's sample makes the exchange of
/// every drive, each apply writes its drive's outputs for the next one.
struct SharedBus<T: Transport> {
    bus: Bus<T>,
    outputs: Vec<Outputs>,
    inputs: Vec<Inputs>,
    fault: Option<ExchangeFault>,
}

/// A CiA 402 drive in cyclic synchronous torque mode on EtherCAT.
pub struct EthercatActuator<T: Transport> {
    shared: Rc<RefCell<SharedBus<T>>>,
    /// This drive's place on the line.
    index: usize,
    master: Master,
    scaling: Scaling,
    outputs: Outputs,
    inputs: Inputs,
    last: Sample,
    link_velocity: FilteredDifference,
    disabled_cycles: u32,
    quick_stop_after_cycles: u32,
    reset_requested: bool,
    last_fault: Option<ExchangeFault>,
    /// The bring-up error repeated in the cycles before this one.
    stuck: Repeats<cia402::State>,
}

/// A repeated bring-up error is logged once, then once per this many cycles (1 s at 2 kHz).
const REPEAT_LOG_CYCLES: u64 = 2000;

/// Counts a condition that repeats cycle after cycle, so that it is logged
/// once when it starts and then once per [`REPEAT_LOG_CYCLES`], not every cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Repeats<K: PartialEq> {
    current: Option<(K, u64)>,
}

impl<K: PartialEq + Copy> Repeats<K> {
    const fn new() -> Self {
        Self { current: None }
    }

    /// This cycle has condition `key`; returns how many cycles in a row it has
    /// held when it should be logged now (1: it just started).
    fn note(&mut self, key: K) -> Option<u64> {
        let n = match self.current {
            Some((k, n)) if k == key => n + 1,
            _ => 1,
        };
        self.current = Some((key, n));
        (n == 1 || n % REPEAT_LOG_CYCLES == 0).then_some(n)
    }

    /// The condition is gone: how long it held, if it did.
    fn clear(&mut self) -> Option<(K, u64)> {
        self.current.take()
    }
}

impl<T: Transport> std::fmt::Debug for EthercatActuator<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EthercatActuator").field("outputs", &self.outputs).field("inputs", &self.inputs).finish()
    }
}

impl<T: Transport> EthercatActuator<T> {
    /// Around a bus already in OP, with one drive.
    pub fn new(bus: Bus<T>, config: &EthercatConfig, period_s: f64) -> Self {
        let mut line = Self::line(bus, std::slice::from_ref(config), period_s);
        line.swap_remove(0)
    }

    /// One actuator per drive of a bus already in OP, drive i with
    /// `configs[i]` (scaling, quick stop, filter). Every cycle they must be
    /// sampled in order: the first one's sample exchanges every drive's data.
    pub fn line(bus: Bus<T>, configs: &[EthercatConfig], period_s: f64) -> Vec<Self> {
        let n = configs.len();
        let first = Outputs { controlword: cia402::cw::SHUTDOWN, target_torque: 0 };
        let shared = Rc::new(RefCell::new(SharedBus {
            bus,
            outputs: vec![first; n],
            inputs: vec![Inputs::default(); n],
            fault: None,
        }));
        configs.iter().enumerate().map(|(i, c)| Self::on(shared.clone(), i, c, period_s)).collect()
    }

    fn on(shared: Rc<RefCell<SharedBus<T>>>, index: usize, config: &EthercatConfig, period_s: f64) -> Self {
        let timeout_cycles = (config.bring_up_timeout_s / period_s).ceil() as u32;
        Self {
            shared,
            index,
            master: Master::new(timeout_cycles),
            scaling: Scaling::new(config),
            outputs: Outputs { controlword: cia402::cw::SHUTDOWN, target_torque: 0 },
            inputs: Inputs::default(),
            last: Sample { x: State::default(), truth: None, u_applied_nm: Some(0.0), flags: 0, drive_error: 0 },
            link_velocity: FilteredDifference::new(config.link_velocity_filter_hz, period_s),
            disabled_cycles: 0,
            quick_stop_after_cycles: config.quick_stop_after_cycles,
            stuck: Repeats::new(),
            reset_requested: false,
            last_fault: None,
        }
    }

    /// The last inputs received.
    pub fn inputs(&self) -> &Inputs {
        &self.inputs
    }

    /// The outputs that go out with the next exchange.
    pub fn outputs(&self) -> &Outputs {
        &self.outputs
    }

    /// Why the last exchange failed (None: it did not).
    pub fn last_fault(&self) -> Option<ExchangeFault> {
        self.last_fault
    }

    /// The bus (shared by the drives of the line; e.g. to reach an in-process device).
    pub fn bus_mut(&mut self) -> RefMut<'_, Bus<T>> {
        RefMut::map(self.shared.borrow_mut(), |s| &mut s.bus)
    }

    /// Log a bring-up error once, then once per [`REPEAT_LOG_CYCLES`] while it repeats.
    fn note_bring_up_error(&mut self, e: Cia402Error) {
        let Cia402Error::Timeout { state, .. } = e;
        match self.stuck.note(state) {
            Some(1) => tracing::warn!("{e}"),
            Some(n) => tracing::warn!("{e} (repeated for {n} cycles)"),
            None => {}
        }
    }

    fn measured(&mut self, i: &Inputs) -> Sample {
        let s = &self.scaling;
        let q2 = f64::from(i.link_position) * s.link_rad_per_count;
        let dq2 = self.link_velocity.step(q2);
        let state = cia402::State::from_statusword(i.statusword);
        let fault = matches!(state, cia402::State::Fault | cia402::State::FaultReactionActive);
        // Not Operation enabled: the drive applies no torque, whatever is commanded.
        let safe = if state == cia402::State::OperationEnabled { 0 } else { STATE_FLAG_SAFE };
        Sample {
            x: State {
                q1_rad: f64::from(i.position) * s.motor_rad_per_count,
                dq1_rad_s: f64::from(i.velocity) * s.rad_s_per_velocity_unit,
                q2_rad: q2,
                dq2_rad_s: dq2,
            },
            truth: None,
            u_applied_nm: Some(f64::from(i.torque) * s.nm_per_permille),
            flags: safe | if fault { STATE_FLAG_DRIVE_FAULT } else { 0 },
            drive_error: if fault { u32::from(i.error_code) } else { 0 },
        }
    }
}

impl<T: Transport> Actuator for EthercatActuator<T> {
    fn sample(&mut self) -> Sample {
        let result = {
            let mut shared = self.shared.borrow_mut();
            if self.index == 0 {
                let SharedBus { bus, outputs, inputs, fault } = &mut *shared;
                *fault = bus.exchange_all(outputs, inputs).err();
            }
            match shared.fault {
                None => Ok(shared.inputs.get(self.index).copied().unwrap_or_default()),
                Some(f) => Err(f),
            }
        };
        match result {
            Ok(inputs) => {
                self.inputs = inputs;
                self.last_fault = None;
                self.last = self.measured(&inputs);
                self.last
            }
            Err(fault) => {
                if self.last_fault != Some(fault) {
                    tracing::warn!("EtherCAT exchange failed: {fault}");
                }
                self.last_fault = Some(fault);
                Sample { flags: self.last.flags | STATE_FLAG_BUS_FAULT, ..self.last }
            }
        }
    }

    fn apply(&mut self, _before_nm: f64, after_nm: f64, _fraction: f64, enabled: bool) -> Applied {
        self.disabled_cycles = if enabled { 0 } else { self.disabled_cycles.saturating_add(1) };
        // Without an enable: zero (or damped) torque first, the quick stop after a grace period.
        let keep_enabled = enabled || self.disabled_cycles <= self.quick_stop_after_cycles;
        let state = cia402::State::from_statusword(self.inputs.statusword);
        let in_fault = matches!(state, cia402::State::Fault);
        let request = Request { enable: keep_enabled, fault_reset: self.reset_requested && in_fault };
        if in_fault {
            self.reset_requested = false;
        }
        let (controlword, allowed) = match self.master.step(self.inputs.statusword, request) {
            Ok(out) => {
                if let Some((state, n)) = self.stuck.clear() {
                    tracing::info!("CiA 402 bring-up left {state:?} after {n} cycles of timeouts");
                }
                (out.controlword, out.torque_allowed)
            }
            Err(e) => {
                self.note_bring_up_error(e);
                (cia402::cw::QUICK_STOP, false)
            }
        };
        let target = if allowed && self.last_fault.is_none() { self.scaling.target_permille(after_nm) } else { 0 };
        self.outputs = Outputs { controlword, target_torque: target };
        if let Some(o) = self.shared.borrow_mut().outputs.get_mut(self.index) {
            *o = self.outputs;
        }
        let u = f64::from(target) * self.scaling.nm_per_permille;
        Applied {
            u_nm: u,
            clipped: (u - after_nm).abs() > self.scaling.nm_per_permille,
            rejected: !after_nm.is_finite(),
        }
    }

    /// One fault-reset edge if the drive is in Fault (no automatic reset).
    fn operator_reset(&mut self) {
        self.reset_requested = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeated_condition_is_logged_once_then_once_per_second_and_again_when_it_changes() {
        let mut r = Repeats::new();
        let logged: Vec<u64> = (0..5000).filter_map(|_| r.note(cia402::State::SwitchOnDisabled)).collect();
        assert_eq!(logged, [1, REPEAT_LOG_CYCLES, 2 * REPEAT_LOG_CYCLES]);
        assert_eq!(r.note(cia402::State::Fault), Some(1), "another condition starts a new count");
        assert_eq!(r.clear(), Some((cia402::State::Fault, 1)));
        assert_eq!(r.note(cia402::State::Fault), Some(1));
    }
}
