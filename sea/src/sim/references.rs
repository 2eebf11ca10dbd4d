//! A reference stream from a CSV file, for `sea sim --references FILE`: the
//! references an application would send, one row each, with the instant it
//! sends it. The in-process loop offers each row to the controller from the
//! cycle it is due, as the controller process takes them from the
//! `sea/reference` topic (the same checks, the same refusals).
//!
//! The header names the columns; `t_s` and `mode` are required, the others
//! default to 0 (`valid_s` 0: `reference.timeout_ms`):
//!
//! ```text
//! t_s,mode,f_nm,q_rad,qd_rad_s,k_nm_per_rad,d_nms_per_rad,valid_s
//! 0.50,force,0.004,,,,,
//! 0.51,impedance,0,0.3,0,0.02,0.0002,
//! ```

use sea_core::config::whole_ns;
use sea_core::msg::{ReferenceMode, ReferenceMsg, Text};

/// The application name the rows are sent as.
pub const CSV_APP: &str = "csv";

/// Why a reference file could not be read (nothing ran).
#[derive(Debug, thiserror::Error)]
pub enum ReferenceCsvError {
    /// No header, or no `t_s` or `mode` column.
    #[error("the header must name at least `t_s` and `mode` (columns: {allowed}); it is `{header}`")]
    Header {
        /// The header found.
        header: String,
        /// The columns allowed.
        allowed: String,
    },
    /// A column the format does not have.
    #[error("column `{name}` unknown (columns: {allowed})")]
    Column {
        /// The column.
        name: String,
        /// The columns allowed.
        allowed: String,
    },
    /// A field that is not what its column needs.
    #[error("line {line}, `{column}` = `{value}`: {allowed}")]
    Field {
        /// 1-based line number.
        line: usize,
        /// The column.
        column: String,
        /// The value found.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}

const COLUMNS: [&str; 8] = ["t_s", "mode", "f_nm", "q_rad", "qd_rad_s", "k_nm_per_rad", "d_nms_per_rad", "valid_s"];

/// The references of `text`, in file order (rows must not go back in time).
pub fn parse(text: &str) -> Result<Vec<ReferenceMsg>, ReferenceCsvError> {
    let allowed = COLUMNS.join(", ");
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let header: Vec<String> =
        lines.next().map(|(_, l)| l.split(',').map(|c| c.trim().to_string()).collect()).unwrap_or_default();
    if let Some(name) = header.iter().find(|c| !COLUMNS.contains(&c.as_str())) {
        return Err(ReferenceCsvError::Column { name: name.clone(), allowed });
    }
    let col = |name: &str| header.iter().position(|c| c == name);
    let (Some(t_col), Some(mode_col)) = (col("t_s"), col("mode")) else {
        return Err(ReferenceCsvError::Header { header: header.join(","), allowed });
    };
    let modes: Vec<&str> = ReferenceMode::ALL[1..].iter().map(|m| m.name()).collect();
    let mut out: Vec<ReferenceMsg> = Vec::new();
    for (i, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let field = |c: Option<usize>| c.and_then(|c| fields.get(c)).copied().unwrap_or("");
        let bad = |column: &str, value: &str, allowed: String| ReferenceCsvError::Field {
            line: i + 1,
            column: column.into(),
            value: value.into(),
            allowed,
        };
        let number = |name: &str| -> Result<f64, ReferenceCsvError> {
            let v = field(col(name));
            if v.is_empty() {
                return Ok(0.0);
            }
            v.parse::<f64>().map_err(|_| bad(name, v, "a number".into()))
        };
        let t_s = number("t_s")?;
        let earlier = out.last().map_or(0, |r| r.t_ns);
        if !t_s.is_finite() || t_s < 0.0 || whole_ns(t_s) < earlier {
            return Err(bad("t_s", field(Some(t_col)), "finite, >= 0 and not before the row above".into()));
        }
        let name = field(Some(mode_col));
        let Some(mode) = ReferenceMode::ALL[1..].iter().find(|m| m.name() == name) else {
            return Err(bad("mode", name, format!("one of {}", modes.join(", "))));
        };
        // The values go as they are: the controller checks them (NaN, limits) and refuses.
        out.push(ReferenceMsg {
            app: Text::new(CSV_APP),
            seq: out.len() as u64 + 1,
            t_ns: whole_ns(t_s),
            valid_s: number("valid_s")?,
            mode: *mode as u32,
            flags: 0,
            f_nm: [number("f_nm")?, 0.0, 0.0],
            q_rad: number("q_rad")?,
            qd_rad_s: number("qd_rad_s")?,
            k_nm_per_rad: number("k_nm_per_rad")?,
            d_nms_per_rad: number("d_nms_per_rad")?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_become_references_and_bad_files_are_refused_naming_line_column_and_value() {
        let r = parse("t_s,mode,f_nm\n0.5,force,0.004\n0.51,hold,\n").unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(
            (r[0].t_ns, r[0].mode, r[0].f_nm[0], r[0].seq),
            (500_000_000, ReferenceMode::Force as u32, 0.004, 1)
        );
        assert_eq!((r[1].mode, r[1].seq), (ReferenceMode::Hold as u32, 2));
        let e = parse("t_s,mode,force\n").unwrap_err().to_string();
        assert!(e.contains("column `force` unknown"), "{e}");
        let e = parse("t_s,f_nm\n").unwrap_err().to_string();
        assert!(e.contains("`t_s` and `mode`"), "{e}");
        let e = parse("t_s,mode\n0.1,push\n").unwrap_err().to_string();
        assert!(e.contains("line 2, `mode` = `push`: one of disable, hold, force, impedance"), "{e}");
        let e = parse("t_s,mode\n0.2,hold\n0.1,hold\n").unwrap_err().to_string();
        assert!(e.contains("line 3, `t_s` = `0.1`"), "{e}");
        let e = parse("t_s,mode,f_nm\n0.1,force,abc\n").unwrap_err().to_string();
        assert!(e.contains("`f_nm` = `abc`: a number"), "{e}");
    }
}
