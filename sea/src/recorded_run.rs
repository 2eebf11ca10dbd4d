//! One headless realtime run of the real stack with the recorder on, for
//! the benchmarks: the processes get exactly the given config (written to a
//! file they read), the record is read back and the files removed.

use sea_core::Config;
use sea_ipc::process::ClockMode;
use sea_ipc::stop::StopFlag;

use crate::record::{read, Record};
use crate::up::{up, UpOptions};

/// Run the stack on `config` for `duration_s` (realtime, SCHED_FIFO and
/// pinning if `realtime_setup`) under the stack prefix `prefix`; the record.
pub fn run(config: &Config, duration_s: f64, realtime_setup: bool, prefix: &str) -> anyhow::Result<Record> {
    run_clocked(config, ClockMode::Realtime, duration_s, realtime_setup, prefix)
}

/// [`run`] with the cycle clock `clock` (lockstep: deterministic, as fast as the stack goes).
pub fn run_clocked(
    config: &Config,
    clock: ClockMode,
    duration_s: f64,
    realtime_setup: bool,
    prefix: &str,
) -> anyhow::Result<Record> {
    let dir = std::env::temp_dir().join(format!("sea-{prefix}-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let record = dir.join("run.rec");
    let config_file = dir.join("config.toml");
    std::fs::write(&config_file, config.to_toml())?;
    let opts = UpOptions {
        prefix: format!("{prefix}{}", std::process::id()),
        clock,
        headless: true,
        no_tui: true,
        duration_s: Some(duration_s),
        record: Some(record.clone()),
        config_file: Some(config_file),
        sets: Vec::new(),
        realtime_setup,
        exe: crate::up::this_exe()?,
        restart: Vec::new(),
    };
    let outcome = up(&opts, config, &StopFlag::manual());
    let rec = outcome.and_then(|o| {
        if !o.clean() {
            anyhow::bail!("the stack did not exit cleanly: {:?}", o.exits);
        }
        Ok(read(&record)?)
    });
    let _ = std::fs::remove_dir_all(&dir);
    rec
}
