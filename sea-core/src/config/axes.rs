//! `[[axis]]`: many actuators in one config. Each axis has a `name` and may
//! override the per-actuator sections as sub-tables (`[axis.nominal]`,
//! `[axis.plant.model]`, `[axis.observer]`, `[axis.controller]`,
//! `[axis.scenario]`, `[axis.reference]`, `[axis.supervisor]`, `[axis.drive.ethercat]`: the
//! drive's interface, identity and scaling); what it
//! does not override comes from the top-level sections. `timing` and `stack`
//! are the robot's. Layering: defaults, the user file, `--set` overrides (of
//! the top-level keys), then each axis's own tables over that. Every axis is
//! a whole [`Config`], validated as one; an error names the axis. A config
//! without `[[axis]]` is one axis, as before.

use super::{layering, Config, BASELINES_TOML, DEFAULT_TOML};
use crate::ConfigError;

pub use crate::msg::AXES_MAX;

/// The sections an axis may override.
const PER_AXIS: [&str; 8] =
    ["nominal", "plant", "observer", "controller", "scenario", "reference", "supervisor", "drive"];

/// One actuator: its name and its whole config.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Name (unique in the robot).
    pub name: String,
    /// Its config: the top level with the axis's own tables over it.
    pub config: Config,
}

/// Every axis of a config, in the order of the file.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// The axes (at least one).
    pub axes: Vec<Axis>,
    /// Whether the config declares axes (`[[axis]]`); false: the one axis of a plain config.
    pub declared: bool,
}

impl Robot {
    /// Defaults, the user TOML, `key=value` overrides, then each `[[axis]]`.
    pub fn load(user_toml: Option<&str>, sets: &[String]) -> Result<Robot, ConfigError> {
        let mut table = layering::layered(&[DEFAULT_TOML, BASELINES_TOML], user_toml, sets)?;
        let Some(axes) = table.remove("axis") else {
            return Ok(Robot::one(Config::from_table(table)?));
        };
        let axes = match axes {
            toml::Value::Array(a) => a,
            _ => return Err(ConfigError::Parse("`axis` must be an array of tables ([[axis]])".into())),
        };
        if axes.is_empty() || axes.len() > AXES_MAX {
            return Err(ConfigError::OutOfRange {
                key: "axis".into(),
                value: axes.len().to_string(),
                allowed: format!("1 to {AXES_MAX} [[axis]] tables"),
            });
        }
        let mut out: Vec<Axis> = Vec::with_capacity(axes.len());
        for (i, value) in axes.into_iter().enumerate() {
            let toml::Value::Table(mut own) = value else {
                return Err(ConfigError::Parse(format!("axis[{i}] must be a table")));
            };
            let name = match own.remove("name") {
                Some(toml::Value::String(n)) if valid_name(&n) => n,
                _ => {
                    return Err(ConfigError::Parse(format!(
                        "axis[{i}] needs a `name`: letters, digits, `-` and `_` (it names the axis's files)"
                    )))
                }
            };
            let named = |e: ConfigError| ConfigError::Axis { name: name.clone(), source: Box::new(e) };
            if out.iter().any(|a| a.name == name) {
                return Err(named(ConfigError::Parse("two axes have this name".into())));
            }
            check_keys(&own).map_err(named)?;
            let mut merged = table.clone();
            layering::merge(&mut merged, own);
            let config = Config::from_table(merged).map_err(named)?;
            out.push(Axis { name, config });
        }
        Ok(Robot { axes: out, declared: true })
    }

    /// The one axis of a plain config.
    pub fn one(config: Config) -> Robot {
        Robot { axes: vec![Axis { name: "axis".into(), config }], declared: false }
    }

    /// The axis called `name`.
    pub fn axis(&self, name: &str) -> Option<&Axis> {
        self.axes.iter().find(|a| a.name == name)
    }
}

/// A name usable as a directory and a topic part: ASCII letters, digits, `-`, `_`.
fn valid_name(n: &str) -> bool {
    !n.is_empty() && n.len() <= 32 && n.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

/// An axis's own tables: only the per-actuator sections, and of `drive` only `ethercat`.
fn check_keys(own: &toml::Table) -> Result<(), ConfigError> {
    for (key, value) in own {
        if !PER_AXIS.contains(&key.as_str()) {
            return Err(ConfigError::Parse(format!(
                "`{key}` cannot be set per axis (allowed: name, {}; timing and stack are the robot's)",
                PER_AXIS.join(", ")
            )));
        }
        if key == "supervisor" && value.as_table().is_some_and(|t| t.contains_key("trip_scope")) {
            return Err(ConfigError::Parse(
                "`supervisor.trip_scope` cannot be set per axis (it is the robot's: set it at the top level)".into(),
            ));
        }
        if key == "drive" {
            if let Some(other) = value.as_table().and_then(|t| t.keys().find(|k| *k != "ethercat")) {
                return Err(ConfigError::Parse(format!(
                    "`drive.{other}` cannot be set per axis (only `drive.ethercat`: the drive's interface, identity and scaling)"
                )));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ControllerKind;

    const ROBOT: &str = r#"
[observer]
bandwidth_rad_s = 700.0

[[axis]]
name = "hip"

[[axis]]
name = "knee"
[axis.plant.model]
m2_kgm2 = 6.0e-6
[axis.controller]
kind = "pid"
"#;

    #[test]
    fn axes_inherit_the_top_level_and_override_their_own_tables() {
        let r = Robot::load(Some(ROBOT), &["scenario.name=\"sine-5hz\"".into()]).unwrap();
        assert!(r.declared);
        let names: Vec<&str> = r.axes.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["hip", "knee"]);
        let (hip, knee) = (&r.axes[0].config, &r.axes[1].config);
        assert_eq!(hip.observer.bandwidth_rad_s, 700.0);
        assert_eq!(knee.observer.bandwidth_rad_s, 700.0, "not overridden: the top level's");
        assert_eq!(knee.scenario.name, hip.scenario.name, "--set reaches every axis");
        assert_eq!(knee.plant.model.m2_kgm2, 6.0e-6);
        assert_eq!(knee.plant.model.k_nm_per_rad, hip.plant.model.k_nm_per_rad, "a sub-table merges key by key");
        assert_eq!((hip.controller.kind, knee.controller.kind), (ControllerKind::Dfdob, ControllerKind::Pid));
        // The hip is the top level itself.
        let alone = Config::load(Some("[observer]\nbandwidth_rad_s = 700.0\n"), &["scenario.name=\"sine-5hz\"".into()]);
        assert_eq!(hip, &alone.unwrap());
    }

    #[test]
    fn a_plain_config_is_one_axis_and_a_robot_is_refused_where_one_axis_runs() {
        let r = Robot::load(None, &[]).unwrap();
        assert!(!r.declared);
        assert_eq!(r.axes.len(), 1);
        assert_eq!(r.axes[0].config, Config::default());
        let e = Config::load(Some(ROBOT), &[]).unwrap_err().to_string();
        assert!(e.contains("2 axes") && e.contains("runs one axis"), "{e}");
    }

    #[test]
    fn errors_name_the_axis_and_the_key() {
        let bad = format!("{ROBOT}\n[[axis]]\nname = \"ankle\"\n[axis.observer]\nbandwidth_rad_s = -5.0\n");
        let e = Robot::load(Some(&bad), &[]).unwrap_err().to_string();
        assert!(e.starts_with("axis `ankle`: ") && e.contains("observer.bandwidth_rad_s"), "{e}");
        let unknown = format!("{ROBOT}\n[[axis]]\nname = \"ankle\"\n[axis.plant]\nfoo = 1\n");
        let e = Robot::load(Some(&unknown), &[]).unwrap_err().to_string();
        assert!(e.starts_with("axis `ankle`: ") && e.contains("foo"), "{e}");
        for (table, what) in [("timing", "`timing` cannot be set per axis"), ("drive", "`drive.backend`")] {
            let key = if table == "timing" { "sample_period_s = 0.001" } else { "backend = \"sim\"" };
            let text = format!("[[axis]]\nname = \"a\"\n[axis.{table}]\n{key}\n");
            let e = Robot::load(Some(&text), &[]).unwrap_err().to_string();
            assert!(e.starts_with("axis `a`: ") && e.contains(what), "{e}");
        }
        let e = Robot::load(Some("[[axis]]\nname = \"a\"\n[axis.supervisor]\ntrip_scope = \"axis\"\n"), &[]);
        assert!(e.unwrap_err().to_string().contains("`supervisor.trip_scope` cannot be set per axis"));
        let e = Robot::load(Some("[[axis]]\nname = \"a\"\n[[axis]]\nname = \"a\"\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("two axes have this name"), "{e}");
        let e = Robot::load(Some("[[axis]]\n[axis.observer]\nbandwidth_rad_s = 5.0\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("axis[0] needs a `name`"), "{e}");
        for bad in ["../x", "/tmp/x", ".", "a/", "a b", ""] {
            let e = Robot::load(Some(&format!("[[axis]]\nname = \"{bad}\"\n")), &[]).unwrap_err();
            assert!(e.to_string().contains("letters, digits"), "{bad:?}: {e}");
        }
        let many: String = (0..=AXES_MAX).map(|i| format!("[[axis]]\nname = \"a{i}\"\n")).collect();
        let e = Robot::load(Some(&many), &[]).unwrap_err().to_string();
        assert!(e.contains("`axis`") && e.contains("1 to 16"), "{e}");
    }

    #[test]
    fn the_ethercat_table_is_per_axis() {
        let text = "[[axis]]\nname = \"a\"\n[axis.drive.ethercat]\nproduct_code = 7\n[[axis]]\nname = \"b\"\n";
        let r = Robot::load(Some(text), &[]).unwrap();
        assert_eq!(r.axes[0].config.drive.ethercat.product_code, 7);
        assert_eq!(r.axes[1].config.drive.ethercat.product_code, 0);
    }
}
