//! drive-io's EtherCAT backend (ethercrab, driven on the calling thread)
//! against the software device over an in-process link: bring-up to OP,
//! CST torque in and positions out (cross-checked against the simulated
//! plant stepped with the same torques), and the fault cases: a lost frame,
//! a working-counter error, a drive fault with its error code that needs an
//! operator reset, and a lost enable (zero torque, then quick stop).

use drive_io::ethercat::actuator::EthercatActuator;
use drive_io::ethercat::bus::{image_of, Bus, ExchangeFault};
use drive_io::stage::{Actuator, DriveStage, Finish};
use ethercat_device::esc_device::AlState;
use ethercat_device::soft_drive::SoftDevice;
use ethercat_wire::cia402::{State, MODE_CST};
use ethercat_wire::link::InProcess;
use plant::SimPlant;
use sea_core::msg::{
    HorizonMsg, SafetyMsg, StateMsg, HORIZON_CAPACITY, STATE_FLAG_BUS_FAULT, STATE_FLAG_DRIVE_FAULT,
    STATE_FLAG_HORIZON, STATE_FLAG_SAFE,
};
use sea_core::Config;

type Stage = DriveStage<EthercatActuator<InProcess<SoftDevice>>>;

/// Exchanges wait this long for the reply, ns: the device answers in the same
/// thread, so only a descheduled test process (a loaded CI machine) is slow;
/// the realtime 300 us would then count an exchange as lost that was not.
const PATIENT_EXCHANGE_NS: u64 = 20_000_000;

fn stage(c: &Config) -> Stage {
    let link = InProcess::new(SoftDevice::new(c));
    let mut bus = Bus::bring_up(&c.drive.ethercat, c.timing.sample_period_s, link).expect("bring-up to OP");
    bus.set_exchange_timeout_ns(PATIENT_EXCHANGE_NS);
    DriveStage::with_actuator(c, EthercatActuator::new(bus, &c.drive.ethercat, c.timing.sample_period_s))
}

fn device(s: &mut Stage) -> std::cell::RefMut<'_, SoftDevice> {
    std::cell::RefMut::map(s.actuator_mut().bus_mut(), |b| b.link_mut().device_mut())
}

/// One cycle with torque `u` (None: no enable); the state sampled at its
/// start. With each command comes a horizon that holds it (gain 0).
fn cycle(s: &mut Stage, u: Option<f64>) -> StateMsg {
    let k = s.seq();
    let state = s.sample(0, 0);
    let lease = SafetyMsg { seq: k, enable: 1, lease_seq: k + 24, ..Default::default() };
    let finish = match u {
        _ if state.flags & STATE_FLAG_BUS_FAULT != 0 => Finish::Missed,
        Some(u) => {
            let f = s.decide(Some((u, 0.0)), Some(&lease));
            s.offer_horizon(&HorizonMsg { seq: k, len: 24, u_ff_nm: [u; HORIZON_CAPACITY], ..Default::default() });
            f
        }
        None => s.decide(Some((0.0, 0.0)), None),
    };
    s.finish(finish);
    state
}

#[test]
fn bring_up_maps_the_pdos_sets_cst_and_reaches_op() {
    let c = Config::default();
    let mut s = stage(&c);
    let image = image_of(&c.drive.ethercat);
    let d = device(&mut s);
    assert_eq!(d.al_state().map(AlState::bits), Some(8), "OP");
    let (rx, tx) = d.mapping();
    assert_eq!((rx, tx), (&image.rx[..], &image.tx[..]));
    assert_eq!(d.objects().mode, MODE_CST);
    drop(d);
    // No enable yet: the drive is kept ready to switch on, torque off.
    for _ in 0..30 {
        cycle(&mut s, None);
    }
    assert_eq!(device(&mut s).cia402_state(), State::ReadyToSwitchOn);
}

#[test]
fn torque_goes_in_and_the_positions_match_the_plant_stepped_with_it() {
    let c = Config::default();
    let mut s = stage(&c);
    let mut states = Vec::new();
    for k in 0..400 {
        states.push(cycle(&mut s, Some(if k < 200 { 0.006 } else { -0.004 })));
    }
    assert_eq!(device(&mut s).cia402_state(), State::OperationEnabled);
    // The torque reported back is the command, a cycle later, to the per mille of rated torque.
    let permille = c.drive.ethercat.rated_torque_nm / 1000.0;
    let on = states.iter().position(|st| st.u_applied_nm != 0.0).expect("torque applied");
    // Shutdown, switch on, enable operation: a controlword per exchange, each seen an exchange later.
    assert!(on <= 8, "torque on after {on} cycles");
    assert!((states[100].u_applied_nm - 0.006).abs() <= permille / 2.0, "{}", states[100].u_applied_nm);
    assert!((states[300].u_applied_nm + 0.004).abs() <= permille / 2.0, "{}", states[300].u_applied_nm);
    assert!(states[199].x[0] > states[on].x[0] + 0.01, "the motor moved forward");
    // Cross-check: a simulated plant stepped with the reported torques gives the same readings to a count.
    let mut plant = SimPlant::new(&c.plant, c.timing.sample_period_s);
    let count = 2.0 * std::f64::consts::PI / c.drive.ethercat.motor_counts_per_rev;
    let mut worst: f64 = 0.0;
    for k in 0..states.len() - 1 {
        let x = plant.measure();
        worst = worst.max((states[k].x[0] - x.q1_rad).abs()).max((states[k].x[2] - x.q2_rad).abs());
        plant.step(states[k + 1].u_applied_nm);
    }
    assert!(worst <= 1.5 * count, "worst position difference {worst} rad (one count = {count})");
}

#[test]
fn a_lost_frame_and_a_working_counter_error_are_bus_faults_then_it_recovers() {
    let c = Config::default();
    let mut s = stage(&c);
    for _ in 0..20 {
        cycle(&mut s, Some(0.002));
    }
    device(&mut s).faults_mut().drop_next = 1;
    let st = cycle(&mut s, Some(0.002));
    assert!(st.flags & STATE_FLAG_BUS_FAULT != 0);
    assert_eq!(s.actuator().last_fault(), Some(ExchangeFault::Lost));
    assert_eq!(cycle(&mut s, Some(0.002)).flags & STATE_FLAG_BUS_FAULT, 0, "the next frame is fine");
    device(&mut s).faults_mut().wkc_error_next = 1;
    let st = cycle(&mut s, Some(0.002));
    assert!(st.flags & STATE_FLAG_BUS_FAULT != 0);
    assert!(matches!(s.actuator().last_fault(), Some(ExchangeFault::WorkingCounter { want: 3, .. })));
    // Bus faults count as missed cycles: the horizon goes on for the budget, then the safe state.
    let budget = c.drive.command_budget_cycles;
    device(&mut s).faults_mut().drop_next = budget + 3;
    let st = cycle(&mut s, Some(0.002));
    cycle(&mut s, Some(0.002));
    let on_horizon = cycle(&mut s, Some(0.002));
    assert!(on_horizon.flags & STATE_FLAG_HORIZON != 0 && on_horizon.flags & STATE_FLAG_SAFE == 0, "{:#x}", st.flags);
    for _ in 3..budget + 3 {
        cycle(&mut s, Some(0.002));
    }
    let st = cycle(&mut s, Some(0.002));
    assert!(st.flags & STATE_FLAG_SAFE != 0, "safe state after the budget: {:#x}", st.flags);
    for _ in 0..10 {
        cycle(&mut s, Some(0.002));
    }
    assert!(cycle(&mut s, Some(0.002)).u_applied_nm > 0.0, "torque back once frames return");
}

#[test]
fn a_drive_fault_is_published_with_its_code_and_needs_an_operator_reset() {
    let c = Config::default();
    let mut s = stage(&c);
    for _ in 0..20 {
        cycle(&mut s, Some(0.003));
    }
    device(&mut s).faults_mut().drive_fault = Some(0x2310);
    let mut st = cycle(&mut s, Some(0.003));
    for _ in 0..5 {
        st = cycle(&mut s, Some(0.003));
    }
    assert!(st.flags & STATE_FLAG_DRIVE_FAULT != 0);
    assert_eq!(st.drive_error, 0x2310);
    assert_eq!(st.u_applied_nm, 0.0);
    // No automatic fault reset, even with the cause gone.
    device(&mut s).faults_mut().drive_fault = None;
    for _ in 0..20 {
        cycle(&mut s, Some(0.003));
    }
    assert_eq!(device(&mut s).cia402_state(), State::Fault);
    s.actuator_mut().operator_reset();
    for _ in 0..15 {
        st = cycle(&mut s, Some(0.003));
    }
    assert_eq!(st.flags & STATE_FLAG_DRIVE_FAULT, 0);
    assert_eq!(device(&mut s).cia402_state(), State::OperationEnabled);
    assert!(st.u_applied_nm > 0.0);
}

#[test]
fn without_an_enable_torque_goes_to_zero_at_once_then_the_drive_is_quick_stopped() {
    let c = Config::default();
    let mut s = stage(&c);
    for _ in 0..20 {
        cycle(&mut s, Some(0.004));
    }
    cycle(&mut s, None);
    // The zero torque goes out with the next exchange and is reported with the one after.
    cycle(&mut s, None);
    assert_eq!(cycle(&mut s, None).u_applied_nm, 0.0);
    assert_eq!(device(&mut s).cia402_state(), State::OperationEnabled, "zero torque first");
    for _ in 0..c.drive.ethercat.quick_stop_after_cycles + 3 {
        cycle(&mut s, None);
    }
    let st = device(&mut s).cia402_state();
    assert!(matches!(st, State::QuickStopActive | State::SwitchOnDisabled | State::ReadyToSwitchOn), "{st:?}");
    // The enable returns: the master brings the drive back to Operation enabled.
    for _ in 0..10 {
        cycle(&mut s, Some(0.004));
    }
    assert_eq!(device(&mut s).cia402_state(), State::OperationEnabled);
}

/// A line of `n` drives (the software device as a chain), one stage each,
/// all brought up in one group.
fn line(c: &Config, n: usize) -> Vec<Stage> {
    let configs = vec![c.clone(); n];
    let link = InProcess::new(SoftDevice::chain(&configs));
    let ethercat: Vec<_> = configs.iter().map(|c| c.drive.ethercat.clone()).collect();
    let mut bus = Bus::bring_up_line(&ethercat, c.timing.sample_period_s, link).expect("bring-up to OP");
    assert_eq!(bus.len(), n);
    bus.set_exchange_timeout_ns(PATIENT_EXCHANGE_NS);
    let actuators = EthercatActuator::line(bus, &ethercat, c.timing.sample_period_s);
    actuators.into_iter().map(|a| DriveStage::with_actuator(c, a)).collect()
}

#[test]
fn a_line_of_four_drives_is_one_exchange_per_cycle_and_each_axis_gets_its_own_torque_and_plant() {
    let c = Config::default();
    let n = 4;
    let mut stages = line(&c, n);
    let torque = |i: usize| 0.002 * (i as f64 + 1.0);
    let mut states: Vec<Vec<StateMsg>> = vec![Vec::new(); n];
    for _ in 0..300 {
        // Sampled in order (the first exchanges every drive's data), then each decided and applied.
        for (i, s) in stages.iter_mut().enumerate() {
            let k = s.seq();
            let state = s.sample(0, 0);
            let lease = SafetyMsg { seq: k, enable: 1, lease_seq: k + 24, ..Default::default() };
            let f = s.decide(Some((torque(i), 0.0)), Some(&lease));
            s.finish(f);
            states[i].push(state);
        }
    }
    let permille = c.drive.ethercat.rated_torque_nm / 1000.0;
    for (i, st) in states.iter().enumerate() {
        // Every drive's state machine came up in the same cycles.
        let on = st.iter().position(|s| s.u_applied_nm != 0.0).expect("torque applied");
        assert!(on <= 8, "axis {i}: torque on after {on} cycles");
        assert!((st[299].u_applied_nm - torque(i)).abs() <= permille / 2.0, "axis {i}: {}", st[299].u_applied_nm);
        assert!(st.iter().all(|s| s.flags & STATE_FLAG_BUS_FAULT == 0), "axis {i}: a bus fault");
    }
    // More torque, further: each axis reads its own plant.
    let moved: Vec<f64> = states.iter().map(|st| st[299].x[0] - st[0].x[0]).collect();
    assert!(moved.windows(2).all(|w| w[1] > w[0] && w[0] > 0.0), "{moved:?}");
    // One exchange per cycle for the whole line.
    let exchanges = device(&mut stages[0]).exchanges();
    assert!((299..=302).contains(&exchanges), "{exchanges} exchanges for 300 cycles");
}
