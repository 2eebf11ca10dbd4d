//! Layering of the configuration as TOML tables: the built-in files, then
//! the user file (partial: only the keys it changes), then `--set key=value`
//! overrides, each over the one before. Strictness (unknown keys, types) is
//! left to deserialisation, ranges to validation.

use crate::ConfigError;

/// The built-in files in order, then `user_toml` (if any), deep-merged, then
/// every `key=value` of `sets` applied (dotted keys, TOML values; bare words
/// are strings).
pub(super) fn layered(built_in: &[&str], user_toml: Option<&str>, sets: &[String]) -> Result<toml::Table, ConfigError> {
    let mut table = toml::Table::new();
    for text in built_in.iter().copied().chain(user_toml) {
        merge(&mut table, parse_table(text)?);
    }
    for assignment in sets {
        apply_set(&mut table, assignment)?;
    }
    Ok(table)
}

/// Parse TOML text as a table; a syntax error names its line.
fn parse_table(text: &str) -> Result<toml::Table, ConfigError> {
    text.parse::<toml::Table>().map_err(|e| {
        let line = e.span().map(|s| text[..s.start.min(text.len())].lines().count().max(1));
        let msg = e.message().trim().replace('\n', " ");
        ConfigError::Parse(match line {
            Some(l) => format!("line {l}: {msg}"),
            None => msg,
        })
    })
}

/// Deep-merge `over` into `base` (tables merge, everything else replaces).
pub(super) fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Apply one `key=value` override: the key must already exist and not be a table.
fn apply_set(table: &mut toml::Table, assignment: &str) -> Result<(), ConfigError> {
    let err = |reason: &str| ConfigError::Set { assignment: assignment.into(), reason: reason.into() };
    let (key, raw) = assignment.split_once('=').ok_or_else(|| err("expected key=value"))?;
    let key = key.trim();
    let raw = raw.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(err("the key is empty"));
    }
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.into()),
    };
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or_default();
    let mut node = table;
    let mut path = String::new();
    for p in parts {
        path = if path.is_empty() { p.to_string() } else { format!("{path}.{p}") };
        node = match node.get_mut(p) {
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(err(&format!("`{path}` is not a table"))),
            None => return Err(err(&format!("unknown key `{path}`"))),
        };
    }
    match node.get(last) {
        Some(toml::Value::Table(_)) => Err(err(&format!("`{key}` is a table; set one of its keys"))),
        Some(_) => {
            node.insert(last.to_string(), value);
            Ok(())
        }
        None => Err(err(&format!("unknown key `{key}`"))),
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, ControllerKind};
    use crate::ConfigError;

    #[test]
    fn sets_override_and_are_validated() {
        let c = Config::load(None, &["observer.bandwidth_rad_s=100".into(), "controller.kind=pid".into()]).unwrap();
        assert_eq!(c.observer.bandwidth_rad_s, 100.0);
        assert_eq!(c.controller.kind, ControllerKind::Pid);
        let e = Config::load(None, &["observer.bandwidth_rad_s=0".into()]).unwrap_err();
        assert!(e.to_string().contains("observer.bandwidth_rad_s"), "{e}");
        let e = Config::load(None, &["observer.bandwdth_rad_s=5".into()]).unwrap_err();
        assert!(e.to_string().contains("unknown key `observer.bandwdth_rad_s`"), "{e}");
        let e = Config::load(None, &["plant.model.m2_kgm2=abc".into()]).unwrap_err();
        assert!(e.to_string().contains("plant.model.m2_kgm2"), "{e}");
        let e = Config::load(None, &["plant.model.m2_kgm2=nan".into()]).unwrap_err();
        assert!(e.to_string().contains("plant.model.m2_kgm2"), "{e}");
    }

    #[test]
    fn user_files_are_partial_and_strict() {
        let c = Config::load(Some("[plant.model]\nm2_kgm2 = 6e-6\n"), &[]).unwrap();
        assert_eq!(c.plant.model.m2_kgm2, 6e-6);
        assert_eq!(c.nominal.m2_kgm2, 4e-6);
        let e = Config::load(Some("[plant]\nfoo = 1\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("foo"), "{e}");
        let e = Config::load(Some("[plant\n"), &[]).unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
        let e = Config::load(Some("[plant.environment]\nmetal_q2_rad = -1.0\n"), &[]).unwrap_err();
        assert!(matches!(e, ConfigError::Order { .. }), "{e}");
    }
}
