//! The one logging setup of every `sea` process (a role of the stack, the
//! dashboard, any other subcommand): `tracing` filtered by `SEA_LOG`
//! (default: warnings), to stderr or appended to a file, with iceoryx2's own
//! log routed through it ([`crate::iox_log`]).
//!
//! It lives here, not in the `sea` executable, because it is part of what
//! every process of the stack does before its loop ([`crate::process`]) and
//! it goes with the iceoryx2 log routing; this is why sea-ipc depends on
//! `tracing-subscriber`.

use std::path::{Path, PathBuf};

use thiserror::Error;
use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// The filter without `SEA_LOG`. ethercrab logs every late reply to a frame
/// whose exchange already timed out; drive-io counts those cycles itself, so
/// that target is quiet by default.
const DEFAULT_FILTER: &str = "warn,ethercrab::pdu_loop::frame_element=off";

/// The log could not be set up.
#[derive(Debug, Error)]
pub enum LogError {
    /// The log file cannot be opened for appending.
    #[error("opening log file {path}: {source}")]
    Open {
        /// The log file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A global subscriber is set already.
    #[error("tracing: {0}")]
    Init(String),
}

/// Log to stderr.
pub fn init_stderr() -> Result<(), LogError> {
    init(None)
}

/// Log to `path` (appended, created if missing, no colours).
pub fn init_file(path: &Path) -> Result<(), LogError> {
    init(Some(path))
}

/// The filter: `SEA_LOG` if it is set and parses, otherwise
/// [`DEFAULT_FILTER`]. Either is a default level and levels per target, comma
/// separated (`warn,drive_io=debug,ethercrab=off`): the target filter of
/// `tracing-subscriber`, without the regex engine behind its `EnvFilter`.
pub fn filter() -> Targets {
    std::env::var("SEA_LOG")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| DEFAULT_FILTER.parse().unwrap_or_else(|_| Targets::new().with_default(LevelFilter::WARN)))
}

fn init(file: Option<&Path>) -> Result<(), LogError> {
    let registry = tracing_subscriber::registry().with(filter());
    let result = match file {
        Some(path) => {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|source| LogError::Open { path: path.to_path_buf(), source })?;
            let layer = tracing_subscriber::fmt::layer().with_ansi(false).with_writer(std::sync::Mutex::new(file));
            registry.with(layer).try_init()
        }
        None => registry.with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr)).try_init(),
    };
    result.map_err(|e| LogError::Init(e.to_string()))?;
    crate::iox_log::route_to_tracing();
    Ok(())
}
