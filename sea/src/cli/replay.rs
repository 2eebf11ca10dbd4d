//! `sea replay`: re-run the observer's and the controller's stages on a
//! record's inputs and compare their outputs with what the processes published.

use std::path::PathBuf;

use clap::Args;

/// `sea replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The record file.
    pub record: PathBuf,
    /// Start at this cycle (after a process restarted there: before it, the stage's history is not in the replay).
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub from_cycle: u64,
}

/// A divergence, as an error: one line per role was printed, the exit code is 1.
#[derive(Debug, thiserror::Error)]
#[error("the replay diverged from the record")]
pub struct Diverged;

/// Replay and print one line per role; a divergence is exit code 1.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let record = crate::record::read(&args.record)?;
    let condition = record.condition();
    if !condition.is_empty() {
        eprintln!("record: {condition}");
    }
    let r = crate::record::replay::replay(&record, args.from_cycle)?;
    for role in [&r.observer, &r.controller] {
        println!("{}", crate::record::replay::describe(role));
    }
    if r.observer.divergence.is_some() || r.controller.divergence.is_some() {
        return Err(Diverged.into());
    }
    Ok(())
}
