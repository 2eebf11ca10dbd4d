//! `sea export --mcap` read back by an independent reader: the Python `mcap`
//! package with `mcap-ros2-support` (its own ros2msg parser and CDR
//! decoder, installed by this test in a venv). Message counts per topic
//! match the record, values match the CSV export bit for bit, log times are
//! the messages' `t_ns`, and the config is in the metadata.

use std::collections::BTreeMap;
use std::process::Command;

use crate::support::{python_with, sea_exe, serial};

#[test]
fn the_mcap_export_reads_back_with_an_independent_reader() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let (rec, csv, mcap) = (dir.path().join("run.rec"), dir.path().join("run.csv"), dir.path().join("run.mcap"));
    let prefix = format!("mcap{}", std::process::id());
    let up = Command::new(sea_exe())
        .args(["up", "--clock", "lockstep", "--headless", "--duration", "1", "--no-rt", "--prefix", &prefix])
        .args(["--record", rec.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(up.status.success(), "{}", String::from_utf8_lossy(&up.stderr));
    let export = Command::new(sea_exe())
        .args(["export", rec.to_str().unwrap(), "--csv", csv.to_str().unwrap(), "--mcap", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(export.status.success(), "{}", String::from_utf8_lossy(&export.stderr));

    let python = python_with("mcap-venv", &["mcap", "mcap-ros2-support"], "mcap_ros2.decoder");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/mcap/read.py");
    let read = Command::new(python).arg(script).arg(&mcap).output().unwrap();
    assert!(read.status.success(), "{}", String::from_utf8_lossy(&read.stderr));
    let got: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();

    // Counts per topic: every frame of the record.
    let record = sea::record::read(&rec).unwrap();
    let mut want: BTreeMap<String, u64> = BTreeMap::new();
    for f in &record.frames {
        *want.entry(format!("/{}", f.topic().name())).or_insert(0) += 1;
    }
    let counts: BTreeMap<String, u64> =
        got["counts"].as_object().unwrap().iter().map(|(k, v)| (k.clone(), v.as_u64().unwrap())).collect();
    assert_eq!(counts, want);
    assert!(got["log_time_is_t_ns"].as_bool().unwrap());
    assert_eq!(got["meta"]["sea.config"]["config.toml"].as_str().unwrap(), record.header.config_toml);

    // Values against the CSV export (row k: t_s, f_des_nm, f_spring_nm, u_nm, ..., q1_rad at column 7).
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<f64>> =
        text.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    let mut checked = 0;
    for k in 0..150usize {
        let (Some(state), Some(next), Some(command)) = (
            got["states"].get(k.to_string()),
            got["states"].get((k + 1).to_string()),
            got["commands"].get(k.to_string()),
        ) else {
            continue;
        };
        let Some(row) = rows.iter().find(|r| (r[0] / 5e-4).round() as usize == k) else { continue };
        let value = |v: &serde_json::Value| f64::from_bits(v.as_u64().unwrap());
        assert_eq!(value(&command["f_des"]), row[1], "f_des of cycle {k}");
        assert_eq!(value(&next["u_applied"]), row[3], "u applied over cycle {k}");
        assert_eq!(value(&state["q1_true"]), row[7], "q1 of cycle {k}");
        assert_eq!(command["schema"], "sea_msgs/msg/CommandMsg");
        checked += 1;
    }
    assert!(checked > 100, "{checked} cycles compared");
    let bytes = std::fs::metadata(&mcap).unwrap().len();
    let messages: u64 = want.values().sum();
    eprintln!("{messages} messages in {bytes} bytes ({:.0} bytes per message)", bytes as f64 / messages as f64);
}
