//! `sea identify`: the two-mass model of the actuator in front of the
//! stack, from a multisine torque excitation with the supervisor active:
//! identified.toml (`[nominal]`), summary.json, fit.png.

use std::path::PathBuf;

use clap::Args;
use sea_core::config::{DriveBackend, EnvironmentKind};

use super::args::{BackendArgs, ConfigArgs, UsageError};
use crate::lab::identify::Link;
use crate::lab::identify_run::{identify, write, IdentifyOptions};
use crate::stack::recorded_run::Runner;

/// What the fit assumes about the link, on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LinkArg {
    /// Nothing touches the link (five parameters).
    Free,
    /// The link rests against the environment, pressed by --offset (seven: the environment's stiffness and damping too).
    Contact,
}

/// `sea identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// What the fit assumes about the link (default: free; on the sim backend, what its environment does).
    #[arg(long, value_enum)]
    pub link: Option<LinkArg>,
    /// Peak of the multisine, N m (default: within half the supervisor's limits and a quarter of the torque limit on the nominal model).
    #[arg(long, value_name = "NM", allow_hyphen_values = true)]
    pub amplitude: Option<f64>,
    /// Constant torque under the multisine, N m (--link contact: what presses the link into the environment).
    #[arg(long, value_name = "NM", allow_hyphen_values = true)]
    pub offset: Option<f64>,
    /// Periods of the multisine analysed (one more runs first).
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub periods: u32,
    /// Run the excitation in process (the same stages, simulated plant) instead of on the stack.
    #[arg(long, conflicts_with_all = ["clock", "no_rt"])]
    pub in_process: bool,
    /// The stack's cycle clock.
    #[arg(long, value_parser = super::args::clock_parser(), default_value = "realtime")]
    pub clock: sea_ipc::process::ClockMode,
    /// No SCHED_FIFO priorities or locked memory.
    #[arg(long)]
    pub no_rt: bool,
    /// drive-io's backend and interface.
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Config file and overrides (`[nominal]` is only where the fit starts; it may be wrong).
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Identify, write the outputs, print the values.
pub fn run(args: &IdentifyArgs) -> anyhow::Result<()> {
    let base = args.config.load(&args.backend.sets())?;
    let link = match (args.link, base.drive.backend, base.plant.environment.kind) {
        (Some(LinkArg::Free), ..) => Link::Free,
        (Some(LinkArg::Contact), ..) => Link::Contact,
        (None, DriveBackend::Sim, EnvironmentKind::SpongeMetal) => Link::Contact,
        (None, ..) => Link::Free,
    };
    if args.in_process && base.drive.backend != DriveBackend::Sim {
        return Err(UsageError("--in-process runs the simulated plant: it needs --backend sim".into()).into());
    }
    let runner = if args.in_process {
        Runner::InProcess
    } else {
        Runner::Stack { clock: args.clock, realtime_setup: !args.no_rt }
    };
    let offset_nm = args.offset.unwrap_or(match link {
        Link::Free => 0.0,
        Link::Contact => DEFAULT_CONTACT_OFFSET_NM,
    });
    let options = IdentifyOptions { link, amplitude_nm: args.amplitude, offset_nm, periods: args.periods, runner };
    let id = identify(&base, &options)?;
    write(&args.out, &id, &base)?;
    println!("assumption: {}", link.assumption());
    let e = &id.excitation;
    println!(
        "excitation: {} tones {}-{} Hz, peak {:.3} mN m (bound by {}) on {:.3} mN m, {} periods of {} s{}",
        e.multisine.tones.len(),
        id.frf.freq_hz.first().copied().unwrap_or(0.0),
        id.frf.freq_hz.last().copied().unwrap_or(0.0),
        e.amplitude_nm * 1e3,
        e.bound_by,
        offset_nm * 1e3,
        id.frf.periods,
        e.multisine.period_s,
        if id.skipped_periods > 0 {
            format!(" ({} left out: cycles missing)", id.skipped_periods)
        } else {
            String::new()
        },
    );
    for p in &id.fit.estimates {
        println!("{:<34} {:>12.5e}  ± {:.2} %", p.name, p.value, p.rel_std_percent);
    }
    println!(
        "fit: q1/u {:.2} %, q2/u {:.2} %, chi2/dof {:.2}",
        id.fit.fit_percent[0], id.fit.fit_percent[1], id.fit.chi2_per_dof
    );
    println!("-> {} (use --config {})", args.out.display(), args.out.join("identified.toml").display());
    Ok(())
}

/// `--link contact`'s default `--offset`, N m: presses the simulated link
/// into the sponge, short of the metal stop behind it.
pub const DEFAULT_CONTACT_OFFSET_NM: f64 = 0.002;
