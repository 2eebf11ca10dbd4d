//! `sea estop`, `sea reset` and `sea param`: operator requests to a running
//! stack, answered by the supervisor or the observer and controller.

use clap::Args;

use super::args::{ConfigArgs, UsageError};

/// `sea estop`, `sea reset`.
#[derive(Debug, Args)]
pub struct OperatorArgs {
    /// Stack prefix.
    #[arg(long, default_value = "default")]
    pub prefix: String,
}

/// `sea param`.
#[derive(Debug, Args)]
pub struct ParamArgs {
    /// Stack prefix.
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// DOb bandwidth g, rad/s (default: from the config).
    #[arg(long, allow_hyphen_values = true)]
    pub dob_bandwidth: Option<f64>,
    /// Closed-loop poles, rad/s, e.g. `--poles=-75,-75,-100,-100` (default: from the config).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    pub poles: Option<Vec<f64>>,
    /// The config the defaults come from (a request is always the full set).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// How long `sea estop|reset|param` wait for an answer.
const ANSWER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// Send an e-stop or reset and print the supervisor's answer.
pub fn run(args: &OperatorArgs, action: sea_core::msg::OperatorAction) -> anyhow::Result<()> {
    let mut op = crate::operator::Operator::connect(&args.prefix, &format!("operator{}", std::process::id()))?;
    match op.request(action, ANSWER_TIMEOUT)? {
        crate::operator::Answer::Done(h) => {
            let state =
                if h.enable == 1 { "torque enabled".to_string() } else { format!("tripped: {}", h.text.as_string()) };
            println!("{action:?} done at cycle {}: {state}", h.seq);
            Ok(())
        }
        crate::operator::Answer::Refused(why) => anyhow::bail!("{action:?} refused: {why}"),
    }
}

/// Send a parameter request and print every answer.
pub fn param(args: &ParamArgs) -> anyhow::Result<()> {
    let config = args.config.load(&[])?;
    let poles = match &args.poles {
        Some(p) if p.len() == 4 => [p[0], p[1], p[2], p[3]],
        Some(p) => return Err(UsageError(format!("--poles: 4 values needed, got {}", p.len())).into()),
        None => config.controller.poles_rad_s,
    };
    let request = sea_core::msg::ParamsMsg {
        dob_bandwidth_rad_s: args.dob_bandwidth.unwrap_or(config.observer.bandwidth_rad_s),
        poles_rad_s: poles,
        ..sea_core::msg::ParamsMsg::from_config(&config)
    };
    let mut op = crate::operator::Operator::connect(&args.prefix, &format!("operator{}", std::process::id()))?;
    let acks = op.params(request, ANSWER_TIMEOUT)?;
    let mut refused = false;
    for a in &acks {
        let who = crate::export::role_name(a.role);
        if a.accepted == 1 {
            println!(
                "{who}: applied at cycle {} (g = {} rad/s, poles {:?})",
                a.seq, a.dob_bandwidth_rad_s, a.poles_rad_s
            );
        } else {
            refused = true;
            println!("{who}: refused: {}", a.text.as_string());
        }
    }
    if refused {
        anyhow::bail!("the request was refused; nothing changed");
    }
    Ok(())
}
