//! The excitation of `sea identify`: not a force controller. The reference
//! value is applied as motor torque, plus a weak collocated PD on the motor
//! that keeps it near where it started. A collocated PD is passive, so the
//! loop is stable for any positive gains whatever the true model: the
//! excitation needs no model to be right ([`ExciteGains`]).

use sea_core::config::ExciteGains;
use sea_core::{NominalModel, State};

use crate::{check_input, limit, ControlError, ControlInput, ControlOutput, ForceController};

/// `u = r(t) - kp (q1 - q1_start) - kd q1'`, limited to `u_max`.
#[derive(Debug, Clone, Copy)]
pub struct Excitation {
    kp_nm_per_rad: f64,
    kd_nms_per_rad: f64,
    u_max_nm: f64,
    park_rad: f64,
}

impl Excitation {
    /// The PD of `gains` on the nominal `m1 + m2` of `model`, output limit `u_max_nm`.
    pub fn new(model: &NominalModel, gains: ExciteGains, u_max_nm: f64) -> Self {
        let j = model.m1_kgm2 + model.m2_kgm2;
        let w = 2.0 * std::f64::consts::PI * gains.centering_hz;
        Self { kp_nm_per_rad: j * w * w, kd_nms_per_rad: 2.0 * j * w, u_max_nm, park_rad: 0.0 }
    }
}

impl ForceController for Excitation {
    fn reset(&mut self, x: &State) {
        self.park_rad = x.q1_rad;
    }

    fn step(&mut self, input: &ControlInput) -> Result<ControlOutput, ControlError> {
        check_input(input)?;
        let x = &input.x;
        let u =
            input.reference.f_nm - self.kp_nm_per_rad * (x.q1_rad - self.park_rad) - self.kd_nms_per_rad * x.dq1_rad_s;
        let (u_nm, saturated) = limit(u, self.u_max_nm);
        Ok(ControlOutput { u_nm, y_rad: x.q2_rad, x_ref: [x.q1_rad, x.dq1_rad_s, x.q2_rad, x.dq2_rad_s], saturated })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::ForceRef;

    #[test]
    fn applies_the_reference_as_torque_and_pulls_back_to_the_start() {
        let m = sea_core::Config::default().nominal;
        let mut e = Excitation::new(&m, ExciteGains { centering_hz: 1.0 }, 0.03);
        e.reset(&State { q1_rad: 0.5, ..State::default() });
        let r = ForceRef { f_nm: 0.002, ..ForceRef::default() };
        let at_start =
            e.step(&ControlInput { x: State { q1_rad: 0.5, ..State::default() }, reference: r, disturbance: None });
        assert_eq!(at_start.unwrap().u_nm, 0.002);
        let away = ControlInput {
            x: State { q1_rad: 0.6, dq1_rad_s: 1.0, ..State::default() },
            reference: r,
            disturbance: None,
        };
        let u = e.step(&away).unwrap().u_nm;
        let j = m.m1_kgm2 + m.m2_kgm2;
        let w = 2.0 * std::f64::consts::PI;
        assert!((u - (0.002 - j * w * w * 0.1 - 2.0 * j * w)).abs() < 1e-15, "{u}");
    }
}
