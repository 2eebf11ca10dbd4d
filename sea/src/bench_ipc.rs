//! `sea bench ipc`: round trips between two processes' worth of ports
//! (two threads, each with its own iceoryx2 node) and, in the same run,
//! over a Unix-domain datagram socket pair.

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use sea_core::msg::{CommandMsg, StateMsg};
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
        let rx = stack.receiver::<StateMsg>(16)?;
        let tx = stack.sender::<CommandMsg>()?;
        let mut done = 0;
        let give_up = Instant::now() + Duration::from_secs(60);
        while done < n && Instant::now() < give_up {
            match rx.try_next()? {
                Some(s) => {
                    tx.send(CommandMsg { seq: s.seq, ..Default::default() })?;
                    done += 1;
                }
                None if poll => std::hint::spin_loop(),
                None => rx.wait(Duration::from_millis(10))?,
            }
        }
        Ok(())
    });
    let stack = Stack::join(prefix, "bench-ping")?;
    let tx = stack.sender::<StateMsg>()?;
    let rx = stack.receiver::<CommandMsg>(16)?;
    std::thread::sleep(Duration::from_millis(100));
    let mut h = Histogram::default();
    for k in 0..n {
        let t0 = now_ns();
        tx.send(StateMsg { seq: k, ..Default::default() })?;
        let give_up = Instant::now() + Duration::from_secs(1);
        loop {
            match rx.try_next()? {
                Some(c) if c.seq == k => break,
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
    crate::up::remove_stack_files(&format!("{prefix}e"));
    crate::up::remove_stack_files(&format!("{prefix}p"));
    Ok(out)
}
