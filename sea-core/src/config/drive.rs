//! `[drive]` and `[drive.ethercat]`: drive-io's command budget, deadline,
//! clamp and safe state, and the CiA 402 drive on EtherCAT.

use serde::{Deserialize, Serialize};

use super::checks::{below_nyquist, check, non_negative, positive};
use crate::msg::HORIZON_CAPACITY;
use crate::ConfigError;

/// drive-io settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// Cycles drive-io goes on without a fresh command, on the controller's
    /// horizon (`u = u_ff - K (x - x_ref)` from the measured state), before the
    /// safe state; at most `HORIZON_CAPACITY`.
    pub command_budget_cycles: u32,
    /// Deadline for the command of a cycle, as a fraction of the period.
    pub deadline_fraction: f64,
    /// drive-io's own torque clamp, whatever the controller sends, N m.
    pub torque_limit_nm: f64,
    /// What the safe state does.
    pub safe_state: SafeState,
    /// Motor-velocity damping of the damped stop, N m s/rad.
    pub damping_nms_per_rad: f64,
    /// Where torque goes and measurements come from.
    pub backend: DriveBackend,
    /// The EtherCAT drive (used with `backend = "ethercat"`).
    pub ethercat: EthercatConfig,
}

impl DriveConfig {
    /// Check the `drive.*` keys (and `drive.ethercat.*`) at sample period
    /// `period_s`, s. The command budget against the supervisor's miss streak
    /// is [`super::Config::validate`]'s.
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        let cb = self.command_budget_cycles as f64;
        let cap = HORIZON_CAPACITY;
        check(
            "drive.command_budget_cycles",
            cb,
            cb <= cap as f64,
            &format!("an integer in 0..={cap} (the horizon a command carries)"),
        )?;
        let df = self.deadline_fraction;
        check("drive.deadline_fraction", df, df > 0.0 && df < 1.0, "> 0 and < 1")?;
        positive("drive.torque_limit_nm", self.torque_limit_nm)?;
        non_negative("drive.damping_nms_per_rad", self.damping_nms_per_rad)?;
        self.ethercat.validate(period_s)
    }
}

/// drive-io's backend: the simulated plant or a real drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriveBackend {
    /// The simulated two-mass plant in drive-io.
    Sim,
    /// A CiA 402 drive on EtherCAT in cyclic synchronous torque mode.
    Ethercat,
}

impl DriveBackend {
    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Ethercat => "ethercat",
        }
    }
}

/// drive-io's safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafeState {
    /// Torque off.
    ZeroTorque,
    /// u = -damping q1' (clamped), bringing the motor to rest.
    Damped,
}

/// A CiA 402 drive on EtherCAT: interface, identity, scaling, objects, timeouts.
///
/// Sign conventions are those of sea-core: positive target torque drives q1
/// positive, positive counts are positive angles. A drive counting the other
/// way is handled with negative `*_counts_per_rev` or `rated_torque_nm`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EthercatConfig {
    /// Network interface of the EtherCAT segment (a raw socket: root or CAP_NET_RAW).
    pub interface: String,
    /// Vendor id the drive must report (0 = any).
    pub vendor_id: u32,
    /// Product code the drive must report (0 = any).
    pub product_code: u32,
    /// Rated torque (0x6076): 1000 per mille of 0x6071 and 0x6077, N m.
    pub rated_torque_nm: f64,
    /// Max torque (0x6072) written at bring-up, per mille of the rated torque.
    pub max_torque_permille: u16,
    /// Quick-stop option code (0x605A) written at bring-up.
    pub quick_stop_option: i16,
    /// Fault reaction option code (0x605E) written at bring-up.
    pub fault_reaction_option: i16,
    /// Motor encoder (0x6064) counts per revolution of q1.
    pub motor_counts_per_rev: f64,
    /// Motor velocity (0x606C) units per rad/s of q1'.
    pub velocity_units_per_rad_s: f64,
    /// Link encoder counts per revolution of q2.
    pub link_counts_per_rev: f64,
    /// Object index of the link encoder (i32 counts), e.g. 0x60E4.
    pub link_encoder_index: u16,
    /// Object subindex of the link encoder.
    pub link_encoder_subindex: u8,
    /// RxPDO mapping object (outputs), 0x1600-0x17FF.
    pub rx_pdo_index: u16,
    /// TxPDO mapping object (inputs), 0x1A00-0x1BFF.
    pub tx_pdo_index: u16,
    /// Low-pass on the link velocity from link-encoder differences, Hz (0 = none).
    pub link_velocity_filter_hz: f64,
    /// Distributed clocks with SYNC0 at the cycle period.
    pub distributed_clocks: bool,
    /// Time each bring-up step may take, s: every AL state transition
    /// (ethercrab's state-transition timeout), the way to OP while process
    /// data flows, and each CiA 402 step of the enable sequence.
    pub bring_up_timeout_s: f64,
    /// Bring-up: how long one PDU (EtherCAT frame) waits for its reply before
    /// ethercrab resends it (3 tries), ms. Not the cyclic exchange's budget
    /// (`exchange_timeout_fraction`).
    pub bring_up_pdu_timeout_ms: u32,
    /// Bring-up: how long one SII EEPROM access may wait for the EEPROM's
    /// busy flag to clear (each wait is at least one PDU round trip), ms.
    pub bring_up_eeprom_timeout_ms: u32,
    /// Bring-up: how long a CoE mailbox exchange (an SDO) may wait for the
    /// device's mailbox to take the request, and again for its response, ms.
    pub bring_up_mailbox_timeout_ms: u32,
    /// Time the cyclic exchange may take before the cycle counts as lost, as a fraction of the period.
    pub exchange_timeout_fraction: f64,
    /// Cycles of zero torque before a quick stop when torque is not enabled.
    pub quick_stop_after_cycles: u32,
}

impl EthercatConfig {
    /// Check the `drive.ethercat.*` keys at sample period `period_s`, s (checked
    /// whatever the backend, so a file is valid or not on its own).
    pub fn validate(&self, period_s: f64) -> Result<(), ConfigError> {
        let e = self;
        let interface_ok = !e.interface.is_empty() && e.interface.len() < 16 && !e.interface.contains(['/', ' ']);
        if !interface_ok {
            return Err(ConfigError::OutOfRange {
                key: "drive.ethercat.interface".into(),
                value: format!("{:?}", e.interface),
                allowed: "an interface name of 1 to 15 characters without '/' or spaces".into(),
            });
        }
        let r = e.rated_torque_nm;
        check("drive.ethercat.rated_torque_nm", r, r != 0.0, "finite and non-zero (negative flips the sign)")?;
        let mt = f64::from(e.max_torque_permille);
        check("drive.ethercat.max_torque_permille", mt, (1.0..=32767.0).contains(&mt), "an integer in 1..=32767")?;
        for (key, v) in [
            ("drive.ethercat.motor_counts_per_rev", e.motor_counts_per_rev),
            ("drive.ethercat.velocity_units_per_rad_s", e.velocity_units_per_rad_s),
            ("drive.ethercat.link_counts_per_rev", e.link_counts_per_rev),
        ] {
            check(key, v, v != 0.0, "finite and non-zero (negative flips the sign)")?;
        }
        let rx = f64::from(e.rx_pdo_index);
        check("drive.ethercat.rx_pdo_index", rx, (5632.0..=6143.0).contains(&rx), "0x1600..=0x17FF")?;
        let tx = f64::from(e.tx_pdo_index);
        check("drive.ethercat.tx_pdo_index", tx, (6656.0..=7167.0).contains(&tx), "0x1A00..=0x1BFF")?;
        let li = f64::from(e.link_encoder_index);
        check(
            "drive.ethercat.link_encoder_index",
            li,
            li >= 8192.0,
            "0x2000..=0xFFFF (a manufacturer or profile object)",
        )?;
        below_nyquist("drive.ethercat.link_velocity_filter_hz", e.link_velocity_filter_hz, period_s)?;
        let b = e.bring_up_timeout_s;
        check("drive.ethercat.bring_up_timeout_s", b, b > 0.0 && b <= 60.0, "> 0 and <= 60 s")?;
        for (key, ms, max) in [
            ("drive.ethercat.bring_up_pdu_timeout_ms", e.bring_up_pdu_timeout_ms, 10_000),
            ("drive.ethercat.bring_up_eeprom_timeout_ms", e.bring_up_eeprom_timeout_ms, 10_000),
            ("drive.ethercat.bring_up_mailbox_timeout_ms", e.bring_up_mailbox_timeout_ms, 60_000),
        ] {
            let v = f64::from(ms);
            check(key, v, (1.0..=f64::from(max)).contains(&v), &format!("an integer in 1..={max} (ms)"))?;
        }
        let x = e.exchange_timeout_fraction;
        check("drive.ethercat.exchange_timeout_fraction", x, x > 0.0 && x < 1.0, "> 0 and < 1 (of the period)")?;
        let q = f64::from(e.quick_stop_after_cycles);
        check("drive.ethercat.quick_stop_after_cycles", q, q <= 100_000.0, "an integer in 0..=100000")
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, DriveBackend};

    #[test]
    fn the_ethercat_table_is_validated_key_by_key() {
        let c = Config::load(
            Some("[drive]\nbackend = \"ethercat\"\n[drive.ethercat]\ninterface = \"enp3s0\"\nlink_encoder_index = 0x2010"),
            &[],
        )
        .unwrap();
        assert_eq!(c.drive.backend, DriveBackend::Ethercat);
        assert_eq!((c.drive.ethercat.interface.as_str(), c.drive.ethercat.link_encoder_index), ("enp3s0", 0x2010));
        for (set, key) in [
            ("drive.ethercat.rated_torque_nm=0", "drive.ethercat.rated_torque_nm"),
            ("drive.ethercat.interface=\"\"", "drive.ethercat.interface"),
            ("drive.ethercat.interface=\"a/b\"", "drive.ethercat.interface"),
            ("drive.ethercat.rx_pdo_index=0x1A00", "drive.ethercat.rx_pdo_index"),
            ("drive.ethercat.tx_pdo_index=0x1600", "drive.ethercat.tx_pdo_index"),
            ("drive.ethercat.link_encoder_index=0x1000", "drive.ethercat.link_encoder_index"),
            ("drive.ethercat.exchange_timeout_fraction=1.0", "drive.ethercat.exchange_timeout_fraction"),
            ("drive.ethercat.motor_counts_per_rev=0", "drive.ethercat.motor_counts_per_rev"),
            ("drive.ethercat.max_torque_permille=0", "drive.ethercat.max_torque_permille"),
            ("drive.ethercat.bring_up_timeout_s=0", "drive.ethercat.bring_up_timeout_s"),
            ("drive.ethercat.bring_up_pdu_timeout_ms=0", "drive.ethercat.bring_up_pdu_timeout_ms"),
            ("drive.ethercat.bring_up_eeprom_timeout_ms=10001", "drive.ethercat.bring_up_eeprom_timeout_ms"),
            ("drive.ethercat.bring_up_mailbox_timeout_ms=0", "drive.ethercat.bring_up_mailbox_timeout_ms"),
            ("drive.ethercat.link_velocity_filter_hz=5000", "drive.ethercat.link_velocity_filter_hz"),
            ("drive.backend=\"can\"", "drive.backend"),
            ("drive.ethercat.interfce=\"x\"", "drive.ethercat.interfce"),
        ] {
            let e = Config::load(None, &[set.into()]).unwrap_err().to_string();
            assert!(e.contains(key), "{set}: {e}");
        }
    }

    #[test]
    fn the_bring_up_timeouts_ride_out_a_host_stall_and_a_refusal_names_key_value_and_range() {
        let e = Config::load(None, &[]).unwrap().drive.ethercat;
        // The defaults: well above the tens of ms a shared VM stalls.
        assert!(e.bring_up_pdu_timeout_ms >= 200, "{}", e.bring_up_pdu_timeout_ms);
        assert!(e.bring_up_eeprom_timeout_ms >= 200, "{}", e.bring_up_eeprom_timeout_ms);
        assert!(e.bring_up_mailbox_timeout_ms >= 200, "{}", e.bring_up_mailbox_timeout_ms);
        let c = Config::load(None, &["drive.ethercat.bring_up_pdu_timeout_ms=500".into()]).unwrap();
        assert_eq!(c.drive.ethercat.bring_up_pdu_timeout_ms, 500);
        let err = Config::load(None, &["drive.ethercat.bring_up_pdu_timeout_ms=20000".into()]).unwrap_err().to_string();
        for part in ["drive.ethercat.bring_up_pdu_timeout_ms", "20000", "1..=10000"] {
            assert!(err.contains(part), "{part} in {err}");
        }
        let err = Config::load(None, &["drive.ethercat.bring_up_mailbox_timeout_ms=0".into()]).unwrap_err().to_string();
        for part in ["drive.ethercat.bring_up_mailbox_timeout_ms", "= 0", "1..=60000"] {
            assert!(err.contains(part), "{part} in {err}");
        }
    }
}
