//! `sea export`: a record to trace.csv (the columns of `sea sim`) and/or MCAP.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

/// `sea export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The record file, or a robot's record directory (`sea up --record DIR`: one `<axis>.rec` per axis).
    pub record: PathBuf,
    /// Write trace.csv here (a robot: a directory with `<axis>.csv` per axis).
    #[arg(long, value_name = "OUT", required_unless_present = "mcap")]
    pub csv: Option<PathBuf>,
    /// Write an MCAP file here (every recorded topic a channel: ros2msg + CDR, for Foxglove and PlotJuggler).
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
}

/// Export the record, or every axis's record of a robot's directory (in
/// the order of their names).
pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    if !args.record.is_dir() {
        let record = crate::record::read(&args.record)?;
        return export_one(&record, args.csv.as_deref(), args.mcap.as_deref());
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&args.record)
        .with_context(|| format!("reading {}", args.record.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "rec"))
        .collect();
    files.sort();
    anyhow::ensure!(
        !files.is_empty(),
        "{}: no .rec files (a robot's record directory has one per axis)",
        args.record.display()
    );
    if let Some(dir) = &args.csv {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut axes = Vec::new();
    for f in &files {
        let name = f.file_stem().map_or(String::new(), |s| s.to_string_lossy().into_owned());
        eprintln!("axis {name}:");
        let csv = args.csv.as_ref().map(|d| d.join(format!("{name}.csv")));
        let record = crate::record::read(f)?;
        export_one(&record, csv.as_deref(), None)?;
        if args.mcap.is_some() {
            axes.push((name, record));
        }
    }
    if let Some(path) = &args.mcap {
        let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let summary = crate::record::mcap::write_robot(&axes, file)?;
        let total: u64 = summary.messages.values().sum();
        println!("{total} messages on {} channels ({} axes) -> {}", summary.messages.len(), axes.len(), path.display());
    }
    Ok(())
}

/// Export one record.
fn export_one(
    record: &crate::record::Record,
    csv: Option<&std::path::Path>,
    mcap: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let ex = crate::record::export::export(record)?;
    for s in crate::record::export::last_statuses(record) {
        eprintln!(
            "{}: {} cycles, {} misses, latency p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
            crate::stack::role_name(s.role),
            s.cycles,
            s.misses,
            s.latency_ns[0] as f64 / 1e3,
            s.latency_ns[1] as f64 / 1e3,
            s.latency_ns[2] as f64 / 1e3,
            s.latency_ns[3] as f64 / 1e3
        );
    }
    let p = &ex.periods;
    eprintln!(
        "drive-io periods: {} normal, {} on the horizon, {} start-up, {} in the safe state after start-up",
        p.normal, p.horizon, p.startup, p.safe
    );
    for (cause, n) in &p.safe_causes {
        eprintln!("  {n} periods in the safe state: {cause}");
    }
    let condition = match record.condition() {
        c if c.is_empty() => String::new(),
        c => format!("; {c}"),
    };
    if let Some(path) = mcap {
        let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let summary = crate::record::mcap::write(record, file)?;
        let total: u64 = summary.messages.values().sum();
        println!("{total} messages on {} channels -> {}{condition}", summary.messages.len(), path.display());
    }
    let Some(csv) = csv else { return Ok(()) };
    let file = std::fs::File::create(csv).with_context(|| format!("creating {}", csv.display()))?;
    crate::sim::trace::write_csv(std::io::BufWriter::new(file), &ex.samples)?;
    println!(
        "{} cycles -> {}{}{condition}",
        ex.samples.len(),
        csv.display(),
        if ex.missing.is_empty() {
            String::new()
        } else {
            let [s, e, c] = ex.missing_by_kind;
            let first: Vec<String> = ex.missing.iter().take(8).map(|k| k.to_string()).collect();
            format!(
                ", {} cycles incomplete (missing {s} states, {e} predictions, {c} commands; cycles {}{})",
                ex.missing.len(),
                first.join(" "),
                if ex.missing.len() > 8 { " ..." } else { "" }
            )
        },
    );
    Ok(())
}
