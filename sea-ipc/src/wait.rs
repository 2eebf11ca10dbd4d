//! How observer and controller wait for their input (see `[stack]`).

use sea_core::config::WaitMode;
use sea_core::msg::Sequenced;

use crate::clock::{now_ns, sleep_until};
use crate::process::{ClockMode, Setup};
use crate::services::{IpcError, Receiver};

/// The blocking wait after polling found nothing, ms (the shortest iceoryx2
/// can do; the caller learns about silence of its producer this often).
pub const FALLBACK_WAIT_MS: u64 = 1;

/// After the spin window, a poller looks this often until the period is over, ns.
pub const SLOW_POLL_NS: u64 = 20_000;

/// The next message on `rx`, waiting as the clock mode and `[stack]` say;
/// `next_due_ns` is when it is due (None: not known yet, e.g. the first).
/// Returns None if nothing arrived in this round (the caller re-checks the
/// stop flag).
///
/// The first message a process takes (`next_due_ns` None) is the first
/// fresh one ([`first_fresh`]).
pub fn next_message<T: crate::services::Transported + Stamped>(
    rx: &Receiver<T>,
    next_due_ns: Option<u64>,
    clock: ClockMode,
    mode: WaitMode,
    period_ns: u64,
    setup: &Setup,
) -> anyhow::Result<Option<T>> {
    let take = || if next_due_ns.is_some() { rx.try_next() } else { first_fresh(rx, period_ns) };
    if let Some(m) = take()? {
        return Ok(Some(m));
    }
    let stack = &setup.config.stack;
    if clock == ClockMode::Realtime && mode == WaitMode::Poll {
        if let Some(due) = next_due_ns.filter(|due| now_ns() < due + period_ns) {
            // Wake just before it is due, spin briefly, then look every
            // SLOW_POLL_NS until the period is over (a late producer).
            let lead = ((stack.wake_lead_us * 1e3) as u64).min(period_ns);
            let spin_until = due + ((stack.spin_us * 1e3) as u64).min(period_ns);
            sleep_until(due.saturating_sub(lead));
            loop {
                if let Some(m) = rx.try_next()? {
                    return Ok(Some(m));
                }
                let now = now_ns();
                if now >= due + period_ns || setup.stop.requested() {
                    break;
                }
                if now < spin_until {
                    std::hint::spin_loop();
                } else {
                    sleep_until((now + SLOW_POLL_NS).min(due + period_ns));
                }
            }
        }
    }
    rx.wait(std::time::Duration::from_millis(FALLBACK_WAIT_MS))?;
    Ok(take()?)
}

/// A message with its publish instant.
pub trait Stamped {
    /// Publish instant, monotonic ns.
    fn t_ns(&self) -> u64;
    /// Whether it is the first of its producer's run (every later one of
    /// that run is worth its answer too).
    fn starts_run(&self) -> bool {
        false
    }
}

impl Stamped for sea_core::msg::Axes<sea_core::msg::StateMsg> {
    fn t_ns(&self) -> u64 {
        self.axes[0].t_ns
    }
    fn starts_run(&self) -> bool {
        self.axes[0].seq == 0
    }
}

/// The first message a process takes after it (re)started: the oldest one
/// waiting if it is fresh (published within the last period) or the first
/// of its producer's run (the stack is just starting and every state is
/// still worth its answer, even when the first cycle of a process is slow),
/// otherwise the newest (what queued during a restart mid-run is stale, and
/// answering it late would only hide the outage).
pub fn first_fresh<T: crate::services::Transported + Stamped>(
    rx: &Receiver<T>,
    period_ns: u64,
) -> Result<Option<T>, IpcError> {
    let Some(oldest) = rx.try_next()? else { return Ok(None) };
    if oldest.starts_run() || now_ns().saturating_sub(oldest.t_ns()) <= period_ns {
        return Ok(Some(oldest));
    }
    Ok(Some(rx.latest()?.unwrap_or(oldest)))
}

/// Messages of one topic matched to cycles: [`BySeq::take`] returns the one
/// of a given cycle, dropping older ones and keeping a newer one for its own
/// cycle (at most [`BySeq::MAX_AHEAD`] cycles ahead: anything further is
/// from another drive-io run and is dropped).
pub struct BySeq<T: crate::services::Transported + Sequenced> {
    rx: Receiver<T>,
    ahead: Option<T>,
}

impl<T: crate::services::Transported + Sequenced> BySeq<T> {
    /// How far ahead of the asked cycle a message is kept, cycles.
    pub const MAX_AHEAD: u64 = 64;

    /// Match the messages of `rx`.
    pub fn new(rx: Receiver<T>) -> Self {
        Self { rx, ahead: None }
    }

    /// The receiver (to block on its event).
    pub fn receiver(&self) -> &Receiver<T> {
        &self.rx
    }

    /// The message of cycle `seq`, if it is in.
    pub fn take(&mut self, seq: u64) -> Result<Option<T>, IpcError> {
        if let Some(a) = self.ahead {
            match a.seq() {
                s if s == seq => return Ok(self.ahead.take()),
                s if s > seq && s - seq <= Self::MAX_AHEAD => return Ok(None),
                _ => self.ahead = None,
            }
        }
        while let Some(m) = self.rx.try_next()? {
            match m.seq() {
                s if s == seq => return Ok(Some(m)),
                s if s > seq && s - seq <= Self::MAX_AHEAD => {
                    self.ahead = Some(m);
                    return Ok(None);
                }
                _ => {}
            }
        }
        Ok(None)
    }
}
