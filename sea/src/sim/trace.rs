//! `trace.csv`: one row per control sample, SI values, a header row.
//!
//! Floats are written with Rust's shortest round-trip formatting, so a trace
//! read back is bit-identical to the run that wrote it.

use std::io::{self, BufRead, Write};

use crate::sim::harness::Sample;

/// The header row (column order of every trace file).
pub const HEADER: &str = "t_s,f_des_nm,f_spring_nm,u_nm,d1_hat_nm,d2_hat_nm,y_rad,q1_rad,q2_rad,dq1_rad_s,dq2_rad_s,f_ext_nm,f_meas_nm,saturated,fault,tripped";

/// Write `samples` as CSV with the header.
pub fn write_csv(mut out: impl Write, samples: &[Sample]) -> io::Result<()> {
    writeln!(out, "{HEADER}")?;
    for s in samples {
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.t_s,
            s.f_des_nm,
            s.f_spring_nm,
            s.u_nm,
            s.d1_hat_nm,
            s.d2_hat_nm,
            s.y_rad,
            s.q1_rad,
            s.q2_rad,
            s.dq1_rad_s,
            s.dq2_rad_s,
            s.f_ext_nm,
            s.f_meas_nm,
            u8::from(s.saturated),
            u8::from(s.fault),
            u8::from(s.tripped)
        )?;
    }
    Ok(())
}

/// Read a trace written by [`write_csv`].
pub fn read_csv(input: impl BufRead) -> io::Result<Vec<Sample>> {
    let bad =
        |line: usize, what: &str| io::Error::new(io::ErrorKind::InvalidData, format!("trace line {line}: {what}"));
    let mut lines = input.lines();
    match lines.next() {
        Some(Ok(h)) if h.trim() == HEADER => {}
        _ => return Err(bad(1, "missing or unknown header")),
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line?;
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad(i + 2, "not a number"))?;
        if v.len() != 16 {
            return Err(bad(i + 2, "expected 16 columns"));
        }
        out.push(Sample {
            t_s: v[0],
            f_des_nm: v[1],
            f_spring_nm: v[2],
            u_nm: v[3],
            d1_hat_nm: v[4],
            d2_hat_nm: v[5],
            y_rad: v[6],
            q1_rad: v[7],
            q2_rad: v[8],
            dq1_rad_s: v[9],
            dq2_rad_s: v[10],
            f_ext_nm: v[11],
            f_meas_nm: v[12],
            saturated: v[13] != 0.0,
            fault: v[14] != 0.0,
            tripped: v[15] != 0.0,
            period_flags: 0,
            q1_meas_rad: f64::NAN,
            q2_meas_rad: f64::NAN,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_bit_exact() {
        let s = Sample {
            t_s: 0.1 + 0.2,
            f_des_nm: 1.0 / 3.0,
            u_nm: -1e-300,
            y_rad: f64::NAN,
            saturated: true,
            ..Sample::default()
        };
        let mut buf = Vec::new();
        write_csv(&mut buf, &[s]).unwrap();
        let back = read_csv(&buf[..]).unwrap();
        assert_eq!(back[0].t_s.to_bits(), s.t_s.to_bits());
        assert_eq!(back[0].f_des_nm.to_bits(), s.f_des_nm.to_bits());
        assert_eq!(back[0].u_nm, s.u_nm);
        assert!(back[0].y_rad.is_nan() && back[0].saturated);
    }
}
