//! `sea gains`: the state-feedback gain K of a pole set.

use clap::Args;

use super::args::{poles_set, ConfigArgs};

/// `sea gains`.
#[derive(Debug, Args)]
pub struct GainsArgs {
    /// Closed-loop poles, rad/s, e.g. `--poles=-75,-75,-100,-100` (default: from the config).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub poles: Option<Vec<f64>>,
    /// Design on the zero-order-hold model (eig(Φ - Γ K) = exp(p T)) instead of the continuous one.
    #[arg(long)]
    pub discrete: bool,
    /// Config file and overrides.
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Format a gain vector as `K = [k1, k2, k3, k4]`.
pub fn format_gains(k: &nalgebra::RowVector4<f64>) -> String {
    format!("K = [{:.6e}, {:.6e}, {:.6e}, {:.6e}]", k[0], k[1], k[2], k[3])
}

/// Print K.
pub fn run(args: &GainsArgs) -> anyhow::Result<()> {
    let extra: Vec<String> = args.poles.iter().map(|p| poles_set(p)).collect();
    let config = args.config.load(&extra)?;
    let poles = config.controller.poles_rad_s;
    let k = if args.discrete {
        sea_core::poles::discrete_gains(&config.nominal, &poles, config.timing.sample_period_s)?
    } else {
        sea_core::poles::continuous_gains(&config.nominal, &poles)?
    };
    println!("{}", format_gains(&k));
    Ok(())
}
