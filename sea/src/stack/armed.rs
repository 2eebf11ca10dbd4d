//! An operator who keeps a realtime stack armed, for scripted runs (the
//! fault tests, the soak's `--rearm`): wait until every axis has torque on,
//! and reset a trip on the way only once it is explained by a measured
//! stall beyond its budget (the host's doing, as an operator at the
//! dashboard would judge it). An unexplained trip is a fault of the stack:
//! it is never reset, and the wait fails naming it.

use std::time::{Duration, Instant};

use anyhow::bail;
use sea_core::msg::{Axes, OperatorAction, SafetyMsg, SAFETY_FLAG_EXPLAINED};
use sea_ipc::operator::{Answer, Operator};

/// How long a latched trip is left to settle before it is judged: a silent
/// process reports how late it woke only once it is back.
pub const SETTLE: Duration = Duration::from_millis(500);

/// [`supervisor::Trip::OtherAxis`]'s code: an axis that only follows another's trip.
const OTHER_AXIS: u32 = 13;

/// Wait (at most `timeout`) until every axis's newest heartbeat enables
/// torque. Explained trips met on the way are reset (their texts are
/// returned); an unexplained one, or no torque by the end, is an error.
pub fn keep_armed(op: &mut Operator, timeout: Duration) -> anyhow::Result<Vec<String>> {
    let end = Instant::now() + timeout;
    let mut newest: Option<Axes<SafetyMsg>> = None;
    // The trip being judged: the cycle it latched in and when it was first seen.
    let mut latched: Option<(u64, Instant)> = None;
    let mut reset = Vec::new();
    loop {
        while let Some(b) = op.next_safety()? {
            newest = Some(b);
        }
        let beats = newest.as_ref().map_or(&[][..], |b| b.as_slice());
        if !beats.is_empty() && beats.iter().all(|h| h.enable == 1) {
            return Ok(reset);
        }
        // The first axis that tripped on its own (the others may only follow it).
        let own = |h: &&SafetyMsg| h.trip_code != 0 && h.trip_code != OTHER_AXIS;
        if let Some(first) = beats.iter().find(own).copied() {
            let since = match latched {
                Some((s, since)) if s == first.trip_seq => since,
                _ => latched.insert((first.trip_seq, Instant::now())).1,
            };
            if since.elapsed() >= SETTLE {
                if let Some(h) = beats.iter().filter(own).find(|h| h.flags & SAFETY_FLAG_EXPLAINED == 0) {
                    bail!("an unexplained trip (code {}): {}", h.trip_code, h.text.as_string());
                }
                if let Answer::Done(_) = op.request(OperatorAction::Reset, Duration::from_millis(100))? {
                    reset.push(first.text.as_string());
                    latched = None;
                    newest = None;
                }
            }
        }
        if Instant::now() >= end {
            let seen: Vec<String> = newest
                .iter()
                .flat_map(|b| b.as_slice())
                .map(|h| format!("enable {} trip {} \"{}\"", h.enable, h.trip_code, h.text.as_string()))
                .collect();
            bail!("no torque within {timeout:?} (the newest heartbeats: {seen:?})");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}
