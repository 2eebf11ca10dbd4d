//! One headless run of the real stack with the recorder on, for the
//! benchmarks and the measuring commands: the processes get exactly the
//! given config (written to a file they read), the record is read back and
//! the files removed. [`trace_of`] runs a config in process or on the stack.

use sea_core::config::Robot;
use sea_core::Config;
use sea_ipc::process::ClockMode;
use sea_ipc::stop::StopFlag;

use crate::record::{read, record_paths, Record};
use crate::sim::harness::{Harness, Sample};
use crate::stack::{up_robot, UpOptions};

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
    let mut records = run_text(&config.to_toml(), clock, duration_s, realtime_setup, prefix)?;
    Ok(records.remove(0))
}

/// The config of a robot of `axes` copies of `config` (`[[axis]]` tables named `a0`, `a1`, ...).
pub fn robot_toml(config: &Config, axes: usize) -> String {
    let mut text = config.to_toml();
    for i in 0..axes {
        text += &format!("\n[[axis]]\nname = \"a{i}\"\n");
    }
    text
}

/// Run the stack on the config `text` (a plain config or a robot) for
/// `duration_s` on `clock`; the record of each axis, in axis order.
pub fn run_text(
    text: &str,
    clock: ClockMode,
    duration_s: f64,
    realtime_setup: bool,
    prefix: &str,
) -> anyhow::Result<Vec<Record>> {
    let robot = Robot::load(Some(text), &[])?;
    let Prepared { dir, record, opts } = prepare(text, clock, duration_s, realtime_setup, prefix)?;
    let outcome = up_robot(&opts, &robot, &StopFlag::manual());
    let records = outcome.and_then(|o| {
        if !o.clean() {
            anyhow::bail!("the stack did not exit cleanly: {:?}", o.exits);
        }
        record_paths(&record, &robot).iter().map(|p| Ok(read(p)?)).collect()
    });
    let _ = std::fs::remove_dir_all(&dir);
    records
}

/// The files and options of one headless recorded run of the stack.
pub(crate) struct Prepared {
    /// A folder of its own in the temp dir (remove it when done).
    pub dir: std::path::PathBuf,
    /// The record (a plain config's file; a robot's folder).
    pub record: std::path::PathBuf,
    /// `sea up`'s options: headless, no preflight, the config from the folder.
    pub opts: UpOptions,
}

/// Write the config `text` into a folder of its own and give the options of
/// a headless run of it for `duration_s` on `clock`, recorded, under the
/// stack prefix `prefix` and this process's id.
pub(crate) fn prepare(
    text: &str,
    clock: ClockMode,
    duration_s: f64,
    realtime_setup: bool,
    prefix: &str,
) -> anyhow::Result<Prepared> {
    let dir = std::env::temp_dir().join(format!("sea-{prefix}-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let record = dir.join("run.rec");
    let config_file = dir.join("config.toml");
    std::fs::write(&config_file, text)?;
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
        exe: crate::stack::this_exe()?,
        restart: Vec::new(),
        skip_doctor: true,
    };
    Ok(Prepared { dir, record, opts })
}

/// Where a run happens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Runner {
    /// The in-process harness (the same stages, no IPC).
    InProcess,
    /// The process stack (`sea up`, recorded) on this cycle clock; SCHED_FIFO if `realtime_setup`.
    Stack {
        /// Realtime (the stack's own latencies count) or lockstep.
        clock: sea_ipc::process::ClockMode,
        /// SCHED_FIFO priorities and locked memory.
        realtime_setup: bool,
    },
}

/// The trace of `config` run by `runner` (the stack's from its record); a
/// supervisor trip is an error (the measuring commands need the whole run).
pub fn trace_of(config: &Config, runner: Runner) -> anyhow::Result<Vec<Sample>> {
    match runner {
        Runner::InProcess => {
            let mut harness = Harness::new(config)?;
            let trace = harness.run();
            if let Some((t, trip)) = harness.trip() {
                anyhow::bail!(
                    "the supervisor tripped at t = {t:.3} s ({trip}); a smaller --amplitude stays within the limits"
                );
            }
            Ok(trace)
        }
        Runner::Stack { clock, realtime_setup } => {
            let duration_s = config.scenario.duration_s;
            let record = run_clocked(config, clock, duration_s, realtime_setup, "run")?;
            let exported = crate::record::export::export(&record)?;
            if exported.samples.iter().any(|s| s.tripped) {
                anyhow::bail!("the supervisor tripped on the stack; a smaller --amplitude stays within the limits");
            }
            Ok(exported.samples)
        }
    }
}
