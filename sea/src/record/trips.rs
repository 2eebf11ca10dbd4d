//! The trips of a run, read from its heartbeats: each latch once, with the
//! text and the explanation it settled on (a silent process says how late
//! it woke only once it is back, so both can change while the trip stays
//! latched), and the cycle it was cleared in.

use sea_core::msg::{SafetyMsg, SAFETY_FLAG_EXPLAINED};
use serde::Serialize;

/// One trip of a run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TripReport {
    /// The cycle it latched at.
    pub seq: u64,
    /// Its time into the run, s.
    pub t_s: f64,
    /// Its code.
    pub code: u32,
    /// What it says (the stall and the budget, for a silence or a miss streak).
    pub text: String,
    /// Explained by a measured stall beyond its budget.
    pub explained: bool,
    /// The cycle of the first heartbeat without it (None: latched to the end).
    pub cleared_seq: Option<u64>,
}

impl TripReport {
    /// Whether cycle `seq` lies within the latch (from the trip to its reset).
    pub fn covers(&self, seq: u64) -> bool {
        seq >= self.seq && self.cleared_seq.is_none_or(|c| seq < c)
    }
}

/// Follows the trips through a run's heartbeats, in the order they were sent.
#[derive(Debug, Default)]
pub struct TripLog {
    latched: Option<u32>,
    /// The trips so far, in the order they latched.
    pub trips: Vec<TripReport>,
}

impl TripLog {
    /// One heartbeat; `period_s` is the sample period, s.
    pub fn on_heartbeat(&mut self, h: &SafetyMsg, period_s: f64) {
        let code = (h.trip_code != 0).then_some(h.trip_code);
        match (code, self.latched) {
            (Some(c), None) => self.trips.push(TripReport {
                seq: h.trip_seq,
                t_s: h.trip_seq as f64 * period_s,
                code: c,
                text: h.text.as_string(),
                explained: h.flags & SAFETY_FLAG_EXPLAINED != 0,
                cleared_seq: None,
            }),
            (Some(_), Some(_)) => {
                if let Some(t) = self.trips.last_mut() {
                    t.text = h.text.as_string();
                    t.explained |= h.flags & SAFETY_FLAG_EXPLAINED != 0;
                }
            }
            (None, Some(_)) => {
                if let Some(t) = self.trips.last_mut() {
                    t.cleared_seq = Some(h.seq);
                }
            }
            (None, None) => {}
        }
        self.latched = code;
    }
}

/// The trips in `heartbeats` (one axis's, in the order they were sent).
pub fn trips<'a>(heartbeats: impl IntoIterator<Item = &'a SafetyMsg>, period_s: f64) -> Vec<TripReport> {
    let mut log = TripLog::default();
    heartbeats.into_iter().for_each(|h| log.on_heartbeat(h, period_s));
    log.trips
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::msg::Text;

    #[test]
    fn a_trip_is_followed_until_its_explanation_settles_and_it_is_cleared() {
        let beat = |seq, code, flags, text: &str| SafetyMsg {
            seq,
            trip_code: code,
            trip_seq: 100,
            flags,
            text: Text::new(text),
            ..Default::default()
        };
        let beats = [
            beat(99, 0, 0, ""),
            beat(100, 7, 0, "observer silent for 41 cycles"),
            beat(101, 7, SAFETY_FLAG_EXPLAINED, "observer silent: it woke 28.8 ms late"),
            beat(150, 0, 0, ""),
            beat(160, 2, 0, "torque"),
        ];
        let trips = trips(&beats, 5e-4);
        assert_eq!(trips.len(), 2);
        assert!(trips[0].explained && trips[0].text.contains("28.8 ms"));
        assert!((trips[0].t_s - 0.05).abs() < 1e-12);
        assert_eq!(trips[0].cleared_seq, Some(150));
        assert!(trips[0].covers(149) && !trips[0].covers(150) && !trips[0].covers(99));
        assert!(!trips[1].explained && trips[1].cleared_seq.is_none() && trips[1].covers(u64::MAX));
    }
}
