//! `sea bench ipc`: round trips between two processes' worth of ports
//! (two threads, each with its own iceoryx2 node) and, in the same run,
//! over a Unix-domain datagram socket pair.

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;
use sea_core::config::AXES_MAX;
use sea_core::msg::{Axes, CommandMsg, StateMsg};
use sea_core::topic::{Topic, Transported};
use sea_ipc::clock::now_ns;
use sea_ipc::histogram::Histogram;
use sea_ipc::services::Stack;
use serde::Serialize;

/// Percentiles of one transport, µs.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTrip {
    /// Transport and wait strategy.
    pub transport: String,
    /// Round trips measured.
    pub samples: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

fn summary(name: &str, h: &Histogram) -> RoundTrip {
    let [p50, p99, p999, max] = h.summary();
    RoundTrip {
        transport: name.into(),
        samples: h.count(),
        p50_us: p50 as f64 / 1e3,
        p99_us: p99 as f64 / 1e3,
        p999_us: p999 as f64 / 1e3,
        max_us: max as f64 / 1e3,
    }
}

/// iceoryx2 ping-pong: state out, command back; `poll` spins, else waits on the event.
fn iceoryx(prefix: &str, n: u64, poll: bool) -> anyhow::Result<Histogram> {
    let p = prefix.to_string();
    let echo = std::thread::spawn(move || -> anyhow::Result<()> {
        let stack = Stack::join(&p, "bench-echo")?;
        let rx = stack.receiver::<Axes<StateMsg>>(16)?;
        let tx = stack.sender::<Axes<CommandMsg>>()?;
        let mut done = 0;
        let give_up = Instant::now() + Duration::from_secs(60);
        while done < n && Instant::now() < give_up {
            match rx.try_next()? {
                Some(s) => {
                    tx.send(Axes::one(CommandMsg { seq: s.axes[0].seq, ..Default::default() }))?;
                    done += 1;
                }
                None if poll => std::hint::spin_loop(),
                None => rx.wait(Duration::from_millis(10))?,
            }
        }
        Ok(())
    });
    let stack = Stack::join(prefix, "bench-ping")?;
    let tx = stack.sender::<Axes<StateMsg>>()?;
    let rx = stack.receiver::<Axes<CommandMsg>>(16)?;
    std::thread::sleep(Duration::from_millis(100));
    let mut h = Histogram::default();
    for k in 0..n {
        let t0 = now_ns();
        tx.send(Axes::one(StateMsg { seq: k, ..Default::default() }))?;
        let give_up = Instant::now() + Duration::from_secs(1);
        loop {
            match rx.try_next()? {
                Some(c) if c.axes[0].seq == k => break,
                Some(_) => {}
                None if Instant::now() > give_up => anyhow::bail!("no echo for {k}"),
                None if poll => std::hint::spin_loop(),
                None => rx.wait(Duration::from_millis(10))?,
            }
        }
        h.record(now_ns() - t0);
        std::thread::sleep(Duration::from_micros(200));
    }
    echo.join().map_err(|_| anyhow::anyhow!("echo thread panicked"))??;
    Ok(h)
}

fn unix_socket(n: u64) -> anyhow::Result<Histogram> {
    let (a, b) = UnixDatagram::pair()?;
    let echo = std::thread::spawn(move || -> std::io::Result<()> {
        let mut buf = [0u8; 128];
        for _ in 0..n {
            let len = b.recv(&mut buf)?;
            b.send(&buf[..len])?;
        }
        Ok(())
    });
    let mut h = Histogram::default();
    let mut buf = [0u8; 128];
    for k in 0..n {
        let t0 = now_ns();
        a.send(&k.to_le_bytes())?;
        a.recv(&mut buf)?;
        h.record(now_ns() - t0);
        std::thread::sleep(Duration::from_micros(200));
    }
    echo.join().map_err(|_| anyhow::anyhow!("echo thread panicked"))??;
    Ok(h)
}

/// Lateness of absolute-deadline sleeps (clock_nanosleep, TIMER_ABSTIME) at a 500 µs period.
fn timer(n: u64) -> Histogram {
    let mut h = Histogram::default();
    let mut due = now_ns() + 1_000_000;
    for _ in 0..n {
        sea_ipc::clock::sleep_until(due);
        h.record(now_ns().saturating_sub(due));
        due += 500_000;
    }
    h
}

/// One axis's state alone, on a copy of the state topic per axis (the
/// alternative to [`Axes`], measured against it: [`robot_round_trips`]).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("sea::bench::OneState")]
#[repr(C)]
pub struct OneState(pub StateMsg);

/// One axis's command alone, on a copy of the command topic per axis.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("sea::bench::OneCommand")]
#[repr(C)]
pub struct OneCommand(pub CommandMsg);

// On copies of the state and command topics of the bench's own stack prefix.
impl Transported for OneState {
    const TOPIC: Topic = Topic::State;
}
impl Transported for OneCommand {
    const TOPIC: Topic = Topic::Command;
}

/// How a robot's messages travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// One topic per axis, a message each.
    TopicPerAxis,
    /// One message of [`AXES_MAX`] axes per cycle (what the stack does).
    FixedCapacity,
}

/// Polling ping-pong of a robot of `axes` axes: every state out, every
/// command back, as the stack's drive-io and controller exchange them.
fn robot_round_trip(prefix: &str, axes: usize, layout: Layout, n: u64) -> anyhow::Result<Histogram> {
    let p = prefix.to_string();
    let give_up = Instant::now() + Duration::from_secs(60);
    let echo = std::thread::spawn(move || -> anyhow::Result<()> {
        let stack = Stack::join(&p, "bench-echo")?;
        let mut done = 0;
        match layout {
            Layout::TopicPerAxis => {
                let rx: Vec<_> = (0..axes).map(|i| stack.receiver_at::<OneState>(i, 16)).collect::<Result<_, _>>()?;
                let tx: Vec<_> = (0..axes).map(|i| stack.sender_at::<OneCommand>(i)).collect::<Result<_, _>>()?;
                let mut got = vec![None; axes];
                while done < n && Instant::now() < give_up {
                    for (g, r) in got.iter_mut().zip(&rx) {
                        if g.is_none() {
                            *g = r.try_next()?;
                        }
                    }
                    if got.iter().all(Option::is_some) {
                        for (g, t) in got.iter_mut().zip(&tx) {
                            let seq = g.take().map_or(0, |s: OneState| s.0.seq);
                            t.publish(OneCommand(CommandMsg { seq, ..Default::default() }))?;
                        }
                        done += 1;
                    } else {
                        std::hint::spin_loop();
                    }
                }
            }
            Layout::FixedCapacity => {
                let rx = stack.receiver::<Axes<StateMsg>>(16)?;
                let tx = stack.sender::<Axes<CommandMsg>>()?;
                while done < n && Instant::now() < give_up {
                    match rx.try_next()? {
                        Some(s) => {
                            let mut c = Axes::<CommandMsg>::new(s.count as usize);
                            for (c, s) in c.axes.iter_mut().zip(&s.axes).take(axes) {
                                c.seq = s.seq;
                            }
                            tx.publish(c)?;
                            done += 1;
                        }
                        None => std::hint::spin_loop(),
                    }
                }
            }
        }
        Ok(())
    });
    let stack = Stack::join(prefix, "bench-ping")?;
    let mut h = Histogram::default();
    std::thread::sleep(Duration::from_millis(100));
    match layout {
        Layout::TopicPerAxis => {
            let tx: Vec<_> = (0..axes).map(|i| stack.sender_at::<OneState>(i)).collect::<Result<_, _>>()?;
            let rx: Vec<_> = (0..axes).map(|i| stack.receiver_at::<OneCommand>(i, 16)).collect::<Result<_, _>>()?;
            std::thread::sleep(Duration::from_millis(100));
            for k in 0..n {
                let t0 = now_ns();
                for t in tx.iter().rev() {
                    t.publish(OneState(StateMsg { seq: k, ..Default::default() }))?;
                }
                let mut back = vec![false; axes];
                while !back.iter().all(|b| *b) {
                    for (b, r) in back.iter_mut().zip(&rx) {
                        if !*b {
                            *b = r.try_next()?.is_some_and(|c| c.0.seq == k);
                        }
                    }
                    anyhow::ensure!(Instant::now() < give_up, "no echo for {k}");
                }
                h.record(now_ns() - t0);
                std::thread::sleep(Duration::from_micros(200));
            }
        }
        Layout::FixedCapacity => {
            let tx = stack.sender::<Axes<StateMsg>>()?;
            let rx = stack.receiver::<Axes<CommandMsg>>(16)?;
            std::thread::sleep(Duration::from_millis(100));
            for k in 0..n {
                let t0 = now_ns();
                let mut s = Axes::<StateMsg>::new(axes);
                for a in s.axes.iter_mut().take(axes) {
                    a.seq = k;
                }
                tx.publish(s)?;
                loop {
                    if rx.try_next()?.is_some_and(|c| c.axes[0].seq == k) {
                        break;
                    }
                    anyhow::ensure!(Instant::now() < give_up, "no echo for {k}");
                }
                h.record(now_ns() - t0);
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }
    echo.join().map_err(|_| anyhow::anyhow!("echo thread panicked"))??;
    Ok(h)
}

/// The robot's exchange (states out, commands back, polling) at 1, 4, 12
/// and 16 axes, a topic per axis and one fixed-capacity message, `n` each.
pub fn robot_round_trips(n: u64) -> anyhow::Result<Vec<RoundTrip>> {
    let _ = sea_ipc::rt::apply(&sea_ipc::rt::RtRequest::default());
    let mut out = Vec::new();
    for axes in [1, 4, 12, AXES_MAX] {
        for (layout, name) in [(Layout::TopicPerAxis, "topic per axis"), (Layout::FixedCapacity, "fixed capacity 16")] {
            let prefix = format!("benchr{}{axes}{}", std::process::id(), layout == Layout::FixedCapacity);
            let h = robot_round_trip(&prefix, axes, layout, n);
            crate::stack::remove_stack_files(&prefix);
            out.push(summary(&format!("{axes} axes, {name}"), &h?));
        }
    }
    Ok(out)
}

/// All three round trips, `n` each.
pub fn ipc(n: u64) -> anyhow::Result<Vec<RoundTrip>> {
    // Same process setup as the stack's processes (timer slack 1 ns; FIFO only if asked by the caller).
    let _ = sea_ipc::rt::apply(&sea_ipc::rt::RtRequest::default());
    let prefix = format!("bench{}", std::process::id());
    let out = vec![
        summary("iceoryx2, event-driven wait", &iceoryx(&format!("{prefix}e"), n, false)?),
        summary("iceoryx2, polling", &iceoryx(&format!("{prefix}p"), n, true)?),
        summary("Unix datagram socket pair", &unix_socket(n)?),
        summary("timer wake-up lateness", &timer(n)),
    ];
    crate::stack::remove_stack_files(&format!("{prefix}e"));
    crate::stack::remove_stack_files(&format!("{prefix}p"));
    Ok(out)
}
