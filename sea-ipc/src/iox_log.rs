//! iceoryx2's own log, routed through `tracing` (target `iceoryx2`): one
//! line per message, without the Debug dump of the object it came from
//! (that goes to `trace`). The stack removes dead nodes' resources on
//! purpose, racing their owners' own cleanup; the warnings those races
//! cause are expected and logged at `debug`. Errors stay errors.

use iceoryx2_log::{set_log_level_from_env_or, set_logger, Log, LogLevel};

/// Warnings of the dead-node cleanup the stack does on purpose.
const EXPECTED_CLEANUP_RACES: [&str; 4] =
    ["already removed", "dead node", "Unable to remove", "does not exist anymore"];

struct ToTracing;

impl Log for ToTracing {
    fn log(&self, level: LogLevel, origin: core::fmt::Arguments, message: core::fmt::Arguments) {
        tracing::trace!(target: "iceoryx2", "origin of the next message: {origin}");
        match level {
            LogLevel::Trace => tracing::trace!(target: "iceoryx2", "{message}"),
            LogLevel::Debug | LogLevel::Info => tracing::debug!(target: "iceoryx2", "{message}"),
            LogLevel::Warn => {
                let text = message.to_string();
                if EXPECTED_CLEANUP_RACES.iter().any(|p| text.contains(p)) {
                    tracing::debug!(target: "iceoryx2", "{text}");
                } else {
                    tracing::warn!(target: "iceoryx2", "{text}");
                }
            }
            LogLevel::Error | LogLevel::Fatal => tracing::error!(target: "iceoryx2", "{message}"),
        }
    }
}

/// Route iceoryx2's log through `tracing` (at most once per process; later calls do nothing).
/// `IOX2_LOG_LEVEL` still sets what iceoryx2 emits (default: warnings and errors).
pub fn route_to_tracing() {
    static LOGGER: ToTracing = ToTracing;
    if set_logger(&LOGGER) {
        set_log_level_from_env_or(LogLevel::Warn);
    }
}
