//! `sea estop`, `sea reset` and `sea param`: operator requests to a running
//! stack, answered by the supervisor or the observer and controller.

use std::time::Duration;

use clap::Args;
use sea_core::config::ControllerKind;
use sea_core::msg::{AckMsg, Role};
use sea_core::poles::parse_poles;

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
    #[arg(long, value_parser = parse_poles, allow_hyphen_values = true)]
    pub poles: Option<[f64; 4]>,
    /// A robot (`[[axis]]`): the axis the request is for, by name, or `all` (default: the first).
    #[arg(long)]
    pub axis: Option<String>,
    /// The config the defaults come from (a request is always the full set).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// How long `sea estop|reset|param` wait for an answer.
const ANSWER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// How long `sea reset` waits for the stack to arm again after an accepted reset.
const ARM_TIMEOUT: Duration = Duration::from_secs(5);

/// Send an e-stop or reset and print the supervisor's answer.
pub fn run(args: &OperatorArgs, action: sea_core::msg::OperatorAction) -> anyhow::Result<()> {
    let mut op = crate::operator::Operator::connect(&args.prefix, &format!("operator{}", std::process::id()))?;
    match op.request(action, ANSWER_TIMEOUT)? {
        crate::operator::Answer::Done(h) => {
            let arming = h.flags & sea_core::msg::SAFETY_FLAG_ARMING != 0;
            let state = match (h.enable, arming) {
                (1, _) => "torque enabled".to_string(),
                (_, true) => h.text.as_string(),
                _ => format!("tripped: {}", h.text.as_string()),
            };
            println!("{action:?} done at cycle {}: {state}", h.seq);
            if arming {
                // A reset arms the stack again: say when torque is back.
                let armed =
                    crate::operator::poll(ARM_TIMEOUT, || Ok(op.safety(Duration::ZERO)?.filter(|h| h.enable == 1)))?;
                match armed {
                    Some(h) => println!("armed at cycle {}: torque enabled", h.seq),
                    None => {
                        let now = op.safety(Duration::ZERO)?.map_or(String::new(), |h| h.text.as_string());
                        println!("not armed within {ARM_TIMEOUT:?}: {now}");
                    }
                }
            }
            Ok(())
        }
        crate::operator::Answer::Refused(why) => anyhow::bail!("{action:?} refused: {why}"),
    }
}

/// Send a parameter request and print every answer.
pub fn param(args: &ParamArgs) -> anyhow::Result<()> {
    let robot = args.config.load_robot(&[])?;
    let axis = match args.axis.as_deref() {
        None => 0,
        Some("all") => sea_core::msg::AXIS_ALL,
        Some(name) => match robot.axes.iter().position(|a| a.name == name) {
            Some(i) => i as u32,
            None => {
                let names: Vec<&str> = robot.axes.iter().map(|a| a.name.as_str()).collect();
                return Err(
                    UsageError(format!("--axis {name}: no such axis (the config has {})", names.join(", "))).into()
                );
            }
        },
    };
    let config = &robot.axes.get(axis as usize).unwrap_or(&robot.axes[0]).config;
    let poles = args.poles.unwrap_or(config.controller.poles_rad_s);
    let request = sea_core::msg::ParamsMsg {
        dob_bandwidth_rad_s: args.dob_bandwidth.unwrap_or(config.observer.bandwidth_rad_s),
        poles_rad_s: poles,
        axis,
        ..sea_core::msg::ParamsMsg::from_config(config)
    };
    let mut op = crate::operator::Operator::connect(&args.prefix, &format!("operator{}", std::process::id()))?;
    let acks = op.params_on(request, robot.axes.len(), ANSWER_TIMEOUT)?;
    let mut refused = false;
    for a in &acks {
        let role = crate::stack::role_name(a.role);
        let who = match robot.axes.get(a.axis as usize).filter(|_| robot.declared) {
            Some(x) => format!("{} {role}", x.name),
            None => role.to_string(),
        };
        if a.accepted == 1 {
            match applied(a) {
                Some(what) => println!("{who}: applied at cycle {} ({what})", a.seq),
                None => println!("{who}: applied at cycle {}", a.seq),
            }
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

/// What an accepted answer's role applied, in the fields that role holds:
/// the observer the DOb bandwidth, the controller the poles and its kind.
fn applied(a: &AckMsg) -> Option<String> {
    match Role::from_u32(a.role)? {
        Role::Observer => Some(format!("g = {} rad/s", a.dob_bandwidth_rad_s)),
        Role::Controller => {
            let kind = ControllerKind::ALL.get(a.controller as usize).map_or("?", |k| k.name());
            Some(format!("poles {:?}, controller {kind}", a.poles_rad_s))
        }
        _ => None,
    }
}
