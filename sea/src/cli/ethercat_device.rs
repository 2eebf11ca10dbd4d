//! `sea ethercat-device`: the software EtherCAT drive on a network interface.

use clap::Args;

use super::args::ConfigArgs;

/// `sea ethercat-device`.
#[derive(Debug, Args)]
pub struct EthercatDeviceArgs {
    /// Network interface to answer EtherCAT frames on.
    #[arg(long, value_name = "IF")]
    pub interface: String,
    /// Drop every n-th frame (no reply).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub drop_every: u32,
    /// Answer every n-th process-data frame with a wrong working counter.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub wkc_error_every: u32,
    /// Raise a drive fault after this many process-data exchanges.
    #[arg(long, value_name = "N", conflicts_with = "drive_fault_on_signal")]
    pub drive_fault_after: Option<u64>,
    /// Raise the drive fault when this process gets SIGUSR1 (at an instant of your choosing).
    #[arg(long)]
    pub drive_fault_on_signal: bool,
    /// The fault's cause goes away this many exchanges after it was raised (default: it stays).
    #[arg(long, value_name = "N")]
    pub drive_fault_for: Option<u64>,
    /// Error code (0x603F) of that drive fault.
    #[arg(long, value_name = "CODE", default_value = "0x2310", value_parser = parse_u16)]
    pub drive_fault_code: u16,
    /// SCHED_FIFO priority (0 = the default scheduler).
    #[arg(long, value_name = "P", default_value_t = 0)]
    pub rt_priority: i32,
    /// Config file and overrides (the plant, the period and `[drive.ethercat]`).
    #[command(flatten)]
    pub config: ConfigArgs,
}

fn parse_u16(s: &str) -> Result<u16, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u16::from_str_radix(hex, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?}: {e} (a number 0..=65535, decimal or 0x hex)"))
}

/// Serve frames until Ctrl-C.
pub fn run(args: &EthercatDeviceArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    use ethercat_device::device_server::{serve, FaultTrigger, Schedule};
    use ethercat_device::soft_drive::Faults;
    // A robot's config ([[axis]]): one SubDevice per axis, in order, on one line.
    let robot = args.config.load_robot(&[])?;
    let configs: Vec<sea_core::Config> = robot.axes.into_iter().map(|a| a.config).collect();
    if args.rt_priority != 0 {
        let req = sea_ipc::rt::RtRequest { fifo_priority: Some(args.rt_priority), lock_memory: true, cpu: None };
        for line in sea_ipc::rt::apply(&req).lines.iter().filter(|l| l.starts_with("not")) {
            tracing::warn!("{line}");
        }
    }
    let trigger = match (args.drive_fault_after, args.drive_fault_on_signal) {
        (Some(n), _) => Some(FaultTrigger::After(n)),
        (None, true) => {
            let flag =
                sea_ipc::stop::on_sigusr1().context("installing the SIGUSR1 handler of --drive-fault-on-signal")?;
            Some(FaultTrigger::Flag(flag))
        }
        (None, false) => None,
    };
    let schedule = Schedule {
        faults: Faults { drop_every: args.drop_every, wkc_error_every: args.wkc_error_every, ..Faults::default() },
        drive_fault: trigger.map(|t| (t, args.drive_fault_code)),
        drive_fault_for: args.drive_fault_for,
    };
    let stop = sea_ipc::stop::StopFlag::install()?;
    let n = configs.len();
    let ready = || eprintln!("software EtherCAT drive ({n} SubDevices) listening on {} (Ctrl-C stops)", args.interface);
    let served = serve(&configs, &args.interface, &schedule, &stop, ready)?;
    eprintln!(
        "{} frames answered, {} not, {} process-data exchanges",
        served.answered, served.unanswered, served.exchanges
    );
    Ok(())
}
