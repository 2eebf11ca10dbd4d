//! How observer and controller wait for their input (see `[stack]`).

use sea_core::config::WaitMode;

use crate::clock::{now_ns, sleep_until};
use crate::process::{ClockMode, Setup};
use crate::services::Receiver;

/// The blocking wait after polling found nothing, ms (the shortest iceoryx2
/// can do; the caller learns about silence of its producer this often).
pub const FALLBACK_WAIT_MS: u64 = 1;

/// The next message on `rx` after one stamped `last_t_ns`, waiting as the
/// clock mode and `[stack]` say; None if nothing arrived in this round (the
/// caller re-checks the stop flag). Shared by observer and controller.
///
/// The first message a process takes (`last_t_ns` None) is the newest one
/// waiting: what queued while it started (a restart mid-run) is stale, and
/// answering it late would only hide the outage.
pub fn next_message<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static>(
    rx: &Receiver<T>,
    last_t_ns: Option<u64>,
    clock: ClockMode,
    mode: WaitMode,
    period_ns: u64,
    setup: &Setup,
) -> anyhow::Result<Option<T>> {
    let take = || if last_t_ns.is_some() { rx.try_next() } else { rx.latest() };
    if let Some(m) = take()? {
        return Ok(Some(m));
    }
    let stack = &setup.config.stack;
    if clock == ClockMode::Realtime && mode == WaitMode::Poll {
        if let Some(t) = last_t_ns {
            let due = t + period_ns;
            let lead = ((stack.wake_lead_us * 1e3) as u64).min(period_ns);
            let spin = ((stack.spin_us * 1e3) as u64).min(period_ns);
            sleep_until(due.saturating_sub(lead));
            let give_up = now_ns().max(due) + spin;
            while now_ns() < give_up && !setup.stop.requested() {
                if let Some(m) = rx.try_next()? {
                    return Ok(Some(m));
                }
                std::hint::spin_loop();
            }
        }
    }
    rx.wait(std::time::Duration::from_millis(FALLBACK_WAIT_MS))?;
    Ok(take()?)
}
