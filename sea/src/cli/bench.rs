//! `sea bench`: the benchmarks (timing belongs in docs/results/, never in tests); each reports the CPU steal of its run.

use clap::{Args, Subcommand};
use sea_core::msg::Role;

use super::args::{toml_value, ConfigArgs, LoopArgs, UsageError};

/// `sea bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to time.
    #[command(subcommand)]
    pub which: BenchKind,
    /// Print one JSON object instead of a table.
    #[arg(long, global = true)]
    pub json: bool,
}

/// The benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchKind {
    /// Observer update and controller step, ns per call.
    Core {
        /// Loop settings (controller, g, ...).
        #[command(flatten)]
        run: LoopArgs,
    },
    /// Round trip over iceoryx2 (event-driven and polling) and a Unix socket pair.
    Ipc {
        /// Round trips per transport.
        #[arg(long, default_value_t = 20_000)]
        samples: u64,
        /// Measure a robot's exchange instead: a topic per axis against one fixed-capacity message, at 1 to 16 axes.
        #[arg(long)]
        axes: bool,
    },
    /// The real stack in realtime mode: latency per hop and end to end, misses, jitter, CPU.
    Pipeline {
        /// Cycle rate, Hz; budgets (`_cycles`) and waits (`stack.*_us`) keep their timing in seconds.
        #[arg(long, default_value_t = 2000.0)]
        rate: f64,
        /// Run length, s.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Axes: a robot of this many copies of the config, every role running all of them.
        #[arg(long, default_value_t = 1)]
        axes: usize,
        /// Do not ask for SCHED_FIFO and locked memory.
        #[arg(long)]
        no_rt: bool,
        /// Config file and overrides.
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// The same scenario in-process and on the realtime stack: RMS force error of each, ratio, safe-state periods and causes.
    Tracking {
        /// Scenario: steps, sine-1hz, sine-5hz, chirp.
        #[arg(long, default_value = "steps")]
        scenario: String,
        /// Run length, s.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        /// Do not ask for SCHED_FIFO and locked memory.
        #[arg(long)]
        no_rt: bool,
        /// Config file and overrides.
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// SIGKILL every process many times during a realtime run (restart, reset): detection, safe state, recovery, kick.
    Faults {
        /// Kills per process.
        #[arg(long, default_value_t = 20)]
        kills: usize,
        /// Seed of the random kill instants.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Do not ask for SCHED_FIFO and locked memory.
        #[arg(long)]
        no_rt: bool,
        /// Config overrides (e.g. `--set supervisor.observer_loss="continue"`).
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// A long realtime run of the whole stack: RSS per role, every trip with its explanation, floor and steal before and after, the record's condition.
    Soak {
        /// Run length, s.
        #[arg(long, default_value_t = 600.0)]
        duration: f64,
        /// How long the floor runs before and after, s.
        #[arg(long, default_value_t = 10.0)]
        floor: f64,
        /// Reset after each trip explained by a stall, so the run arms again and goes on (the soak only).
        #[arg(long)]
        rearm: bool,
        /// Do not ask for SCHED_FIFO and locked memory.
        #[arg(long)]
        no_rt: bool,
        /// Config file and overrides.
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// The dashboard's frame time (messages folded in + full draw, off screen).
    Dashboard {
        /// Terminal columns.
        #[arg(long, default_value_t = 120)]
        cols: u16,
        /// Terminal rows.
        #[arg(long, default_value_t = 40)]
        rows: u16,
    },
    /// The whole in-process closed loop with plant substeps: real-time factor.
    Sim {
        /// Loop settings (scenario, substeps, ...).
        #[command(flatten)]
        run: LoopArgs,
        /// Copies of the axis stepped in the same cycles (1 to 16).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=sea_core::config::AXES_MAX as i64))]
        axes: u16,
    },
}

/// Run one benchmark and print its table or JSON.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    // The host's steal over each benchmark's own run (a figure measured while
    // the hypervisor took 40 % of the CPU is marked as such).
    let steal = crate::host::StealMeter::start();
    match &args.which {
        BenchKind::Core { run } => {
            let b = crate::bench::core(&run.load()?, 15)?;
            if args.json {
                println!("{}", json_with_steal(&b, steal.percent())?);
            } else {
                println!(
                    "machine: {cpu}, {} threads",
                    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
                );
                println!(
                    "observer update          {:8.1} ns (median of {} batches of {})",
                    b.observer_ns, b.batches, b.steps_per_batch
                );
                println!("controller step (dfdob)  {:8.1} ns", b.controller_ns);
                println!("observer + controller    {:8.1} ns", b.observer_plus_controller_ns);
                println!("{}", steal_line(steal.percent()));
            }
        }
        BenchKind::Pipeline { rate, duration, axes, no_rt, config } => {
            if !(1..=sea_core::config::AXES_MAX).contains(axes) {
                return Err(UsageError(format!("--axes {axes}: must be 1 to {}", sea_core::config::AXES_MAX)).into());
            }
            if !(rate.is_finite() && *rate >= 10.0 && *rate <= 50_000.0) {
                return Err(UsageError(format!("--rate {rate}: must be between 10 and 50000 Hz")).into());
            }
            if !(duration.is_finite() && *duration > 0.0) {
                return Err(UsageError(format!("--duration {duration}: must be > 0 s")).into());
            }
            let base = config.load(&[])?;
            let p = crate::bench::pipeline::pipeline(&base, &config.sets, *rate, *duration, !no_rt, *axes)?;
            if args.json {
                println!("{}", serde_json::to_string(&p)?);
            } else {
                let f = &p.floor;
                println!("machine: {cpu}; {} Hz, {} axes, {} cycles", p.rate_hz, p.axes, p.cycles);
                println!(
                    "floor ({} bare FIFO timer(s), {} wake-ups each) lateness us: p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}; late (> {:.0} us) {:.2e} of cycles; stalls {:?}",
                    f.threads, f.cycles, f.late_us[0], f.late_us[1], f.late_us[2], f.late_us[3], f.deadline_us, f.late_fraction, f.stalls
                );
                println!(
                    "CPU steal: {} over the floor, {} over the stack's run",
                    pct(p.floor_steal_pct),
                    pct(p.steal_pct)
                );
                println!(
                    "end to end (state -> command) us: p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1} (p99 {}, p99.9 {} the floor)",
                    p.e2e_p50_us, p.e2e_p99_us, p.e2e_p999_us, p.e2e_max_us, times(p.e2e_p99_to_floor), times(p.e2e_p999_to_floor)
                );
                println!(
                    "misses {} ({:.2e}, {} the floor's late fraction); commands without a complete estimate {:.2e}; periods on the horizon {}, in the safe state {}",
                    p.misses, p.miss_rate, times(p.misses_to_floor), p.estimate_late_fraction, p.horizon_periods, p.safe_periods
                );
                for trip in &p.trips {
                    println!("  trip: {trip}");
                }
                println!("drive-io wake-up lateness us (p50, p99, p99.9, max): {:?}", p.drive_late_us);
                println!("observer: state k -> prediction k+1 us (p50, p99, p99.9, max): {:?}", p.observer_hop_us);
                println!("CPU % of one core: {:?}, total {:.1}", p.cpu_percent, p.cpu_percent_total);
                println!("RMS force error {:.4} mN m", p.rms_error_nm * 1e3);
            }
            if let Some(why) = &p.refused {
                anyhow::bail!("no ratio to the floor: {why}");
            }
        }
        BenchKind::Tracking { scenario, duration, no_rt, config } => {
            if !(duration.is_finite() && *duration > 0.0 && *duration <= 3600.0) {
                return Err(UsageError(format!("--duration {duration}: must be > 0 and <= 3600 s")).into());
            }
            let base = config.load(&[format!("scenario.name={}", toml_value(scenario.as_str()))])?;
            let t = crate::bench::tracking::tracking(&base, *duration, !no_rt)?;
            if args.json {
                println!("{}", serde_json::to_string(&t)?);
            } else {
                println!("machine: {cpu}; {} for {} s, {} cycles", t.scenario, t.duration_s, t.cycles);
                println!(
                    "RMS force error from the arming on (cycle {:?}): in-process {:.4} mN m, realtime stack {:.4} mN m: {}",
                    t.armed_at,
                    t.in_process_rms_nm * 1e3,
                    t.realtime_rms_nm * 1e3,
                    times(t.rms_ratio)
                );
                println!("{}", steal_line(t.steal_pct));
                println!(
                    "safe-state periods {} (start-up {}), on the horizon {}, misses {}, commands without a complete estimate {:.2e}",
                    t.safe_periods, t.startup_periods, t.horizon_periods, t.misses, t.estimate_late_fraction
                );
                println!(
                    "longest spell without a command {} cycles, longest gap between heartbeats {:.1} ms",
                    t.longest_command_gap, t.longest_heartbeat_gap_ms
                );
                for (role, (ms, stalls)) in &t.lateness {
                    println!("  {role}: woke at worst {ms:.1} ms late, {stalls} stalls (more than a period late)");
                }
                for (cause, n) in &t.safe_causes {
                    println!("  {n} periods: {cause}");
                }
                for trip in &t.trips {
                    println!("  trip: {trip}");
                }
            }
            if let Some(why) = &t.refused {
                anyhow::bail!("no RMS ratio: {why}");
            }
        }
        BenchKind::Ipc { samples, axes } => {
            let rows =
                if *axes { crate::bench::ipc::robot_round_trips(*samples)? } else { crate::bench::ipc::ipc(*samples)? };
            if args.json {
                println!("{}", json_with_steal(&rows, steal.percent())?);
            } else {
                println!("machine: {cpu}; round trip, µs");
                for r in rows {
                    println!(
                        "{:32} n={:6} p50 {:7.1} p99 {:7.1} p99.9 {:7.1} max {:8.1}",
                        r.transport, r.samples, r.p50_us, r.p99_us, r.p999_us, r.max_us
                    );
                }
                println!("{}", steal_line(steal.percent()));
            }
        }
        BenchKind::Faults { kills, seed, no_rt, config } => {
            if config.config.is_some() {
                return Err(UsageError("bench faults takes --set overrides only".into()).into());
            }
            config.load(&[])?;
            let mut rows = Vec::new();
            for role in [Role::Controller, Role::Supervisor, Role::Observer, Role::DriveIo] {
                rows.push(crate::bench::faults::role(role, *kills, &config.sets, *seed, !no_rt)?);
            }
            if args.json {
                println!("{}", json_with_steal(&rows, steal.percent())?);
            } else {
                println!("{}", steal_line(steal.percent()));
                println!("machine: {cpu}; {kills} kills per process (cycles of 0.5 ms; min / median / max)");
                let f = |s: &Option<crate::bench::faults::Spread>, scale: f64| {
                    s.map_or("-".to_string(), |s| {
                        format!("{:.1} / {:.1} / {:.1}", s.min * scale, s.median * scale, s.max * scale)
                    })
                };
                for r in rows {
                    println!(
                        "{:10} analysed {}/{} | detect {} | safe {} | max |u| after kill {:.2} mN m | |u| at resume mN m {} | recovery ms {} | outage ms {} | kick mN m {} | error growth mN m {} | lost {} | commands without state {}",
                        r.role,
                        r.analysed,
                        r.kills,
                        f(&r.detect_cycles, 1.0),
                        f(&r.safe_cycles, 1.0),
                        r.max_torque_after_kill_nm * 1e3,
                        f(&r.max_torque_resume_nm, 1e3),
                        f(&r.recovery_ms, 1.0),
                        f(&r.outage_ms, 1.0),
                        f(&r.kick_nm, 1e3),
                        f(&r.error_growth_nm, 1e3),
                        r.lost_messages,
                        r.commands_without_state
                    );
                    if !r.lost.is_empty() {
                        println!("{:10} lost: {:?}", "", r.lost);
                    }
                    if !r.trips_between_kills.is_empty() {
                        println!("{:10} trips between kills (reset before the next): {:?}", "", r.trips_between_kills);
                    }
                }
            }
        }
        BenchKind::Soak { duration, floor, rearm, no_rt, config } => {
            if !(duration.is_finite() && *duration >= 10.0 && *duration <= 86_400.0) {
                return Err(UsageError(format!("--duration {duration}: must be >= 10 and <= 86400 s")).into());
            }
            if !(floor.is_finite() && *floor > 0.0 && *floor <= 600.0) {
                return Err(UsageError(format!("--floor {floor}: must be > 0 and <= 600 s")).into());
            }
            let s = crate::bench::soak::soak(&config.load(&[])?, *duration, *floor, *rearm, !no_rt)?;
            if args.json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                println!("machine: {cpu}");
                for line in crate::bench::soak::lines(&s) {
                    println!("{line}");
                }
            }
            if !s.sound() {
                anyhow::bail!(
                    "the soak found {} unexplained trip(s) or an incomplete record / lost frames",
                    s.unexplained_trips
                );
            }
        }
        BenchKind::Dashboard { cols, rows } => {
            let b = crate::bench::dashboard(*cols, *rows, 300)?;
            if args.json {
                println!("{}", json_with_steal(&b, steal.percent())?);
            } else {
                println!(
                    "machine: {cpu}; dashboard {}x{}: {:.2} ms per frame (median of 300, max {:.2}): {:.0} fps possible on one core (it runs at {})",
                    b.size.0, b.size.1, b.frame_ms, b.max_frame_ms, b.fps_possible, tui::run::FPS
                );
                println!("{}", steal_line(steal.percent()));
            }
        }
        BenchKind::Sim { run, axes } => {
            let b = crate::bench::sim(&run.load()?, usize::from(*axes), 15)?;
            if args.json {
                println!("{}", json_with_steal(&b, steal.percent())?);
            } else {
                println!("machine: {cpu}");
                println!(
                    "closed loop, {} axes: {:.1} s simulated in {:.4} s wall (median of 15): {:.0}x real time (best {:.0}x), {:.0} ns per cycle ({} RK4 substeps)",
                    b.axes, b.simulated_s, b.wall_s, b.realtime_factor, b.realtime_factor_best, b.ns_per_sample, b.substeps
                );
                println!("{}", steal_line(steal.percent()));
            }
        }
    }
    Ok(())
}

/// A percentage or `-` where it could not be measured.
fn pct(p: Option<f64>) -> String {
    p.map_or("-".into(), |p| format!("{p:.1} %"))
}

/// A ratio, or `no ratio` where the run was not comparable.
fn times(r: Option<f64>) -> String {
    r.map_or("no ratio".into(), |r| format!("{r:.2}x"))
}

/// The steal line every benchmark's printout ends with.
fn steal_line(p: Option<f64>) -> String {
    format!("CPU steal over the run: {}", pct(p))
}

/// `value` as JSON with the run's steal: a key of an object, or beside the
/// rows of a list (`{"rows": [...], "steal_pct": S}`).
fn json_with_steal<T: serde::Serialize>(value: &T, steal: Option<f64>) -> anyhow::Result<String> {
    let v = serde_json::to_value(value)?;
    let out = match v {
        serde_json::Value::Object(mut o) => {
            o.insert("steal_pct".into(), serde_json::json!(steal));
            serde_json::Value::Object(o)
        }
        rows => serde_json::json!({ "rows": rows, "steal_pct": steal }),
    };
    Ok(serde_json::to_string(&out)?)
}
