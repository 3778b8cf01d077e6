//! Tracing setup: human-readable lines on stderr, JSON lines in
//! `<run_dir>/<run>/<service>.log`.
//!
//! The run id comes from `REFLEX_RUN` (the supervisor sets it for every child,
//! so one run's logs share a directory) or, when unset, the UTC start time.
//! The filter comes from `RUST_LOG` (default `info`).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt;
use tracing_subscriber::fmt::writer::BoxMakeWriter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Environment variable naming the current run.
pub const RUN_ENV: &str = "REFLEX_RUN";

/// Why logging could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LoggingError {
    /// The log file (or its directory) could not be created or opened.
    #[error("cannot create log file {}: {source}", path.display())]
    File {
        /// The log file, `<run_dir>/<service>.log`.
        path: PathBuf,
        /// Why creating the directory or opening the file failed.
        source: std::io::Error,
    },
    /// A global tracing subscriber is already set (`init` called twice).
    #[error("a tracing subscriber is already installed in this process")]
    AlreadyInstalled,
}

/// The run id: `REFLEX_RUN`, or the UTC time now as `YYYYMMDDTHHMMSSZ`.
pub fn run_id() -> String {
    match std::env::var(RUN_ENV) {
        Ok(run) if !run.is_empty() && !run.contains('/') => run,
        _ => utc_timestamp(std::time::SystemTime::now()),
    }
}

/// `YYYYMMDDTHHMMSSZ` for a system time (civil-from-days, no time-zone data needed).
pub fn utc_timestamp(t: std::time::SystemTime) -> String {
    let secs = t
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

/// Days since 1970-01-01 → (year, month, day) in the proleptic Gregorian calendar.
pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// The directory of the current run under a runs root: `<root>/<run_id()>`.
pub fn run_dir_under(root: &Path) -> PathBuf {
    root.join(run_id())
}

/// Which human-readable lines a process writes, and where.
#[derive(Default)]
pub enum StderrLog {
    /// To stderr, the same selection as the log file (`RUST_LOG`, default `info`).
    #[default]
    All,
    /// Only warnings and errors, through this writer (e.g. one that keeps a
    /// terminal's progress line intact); the log file still gets everything.
    WarningsTo(BoxMakeWriter),
}

/// Installs the process's tracing subscriber. With `run_dir` (the run's own
/// directory, e.g. `runs/<run>`, as the supervisor passes with `--run-dir`),
/// JSON lines also go to `<run_dir>/<service>.log`; returns that path.
pub fn init(service: &str, run_dir: Option<&Path>) -> Result<Option<PathBuf>, LoggingError> {
    init_with(service, run_dir, StderrLog::All)
}

/// [`init`] with the human-readable lines chosen by `human`.
pub fn init_with(
    service: &str,
    run_dir: Option<&Path>,
    human: StderrLog,
) -> Result<Option<PathBuf>, LoggingError> {
    let filter = || EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let (writer, human_filter) = match human {
        StderrLog::All => (BoxMakeWriter::new(std::io::stderr), filter()),
        StderrLog::WarningsTo(writer) => (writer, EnvFilter::new("warn")),
    };
    let stderr = fmt::layer()
        .with_writer(writer)
        .with_target(false)
        .with_filter_fn(human_filter);
    let (json, path) = match run_dir {
        Some(dir) => {
            let path = dir.join(format!("{service}.log"));
            // Not world-writable whatever the umask (crate::access).
            crate::access::create_run_dir(dir).map_err(|source| LoggingError::File {
                path: path.clone(),
                source,
            })?;
            let file =
                crate::access::append_run_file(&path).map_err(|source| LoggingError::File {
                    path: path.clone(),
                    source,
                })?;
            let layer = fmt::layer()
                .json()
                .with_writer(Mutex::new(file))
                .with_filter_fn(filter());
            (Some(layer), Some(path))
        }
        None => (None, None),
    };
    tracing_subscriber::registry()
        .with(stderr)
        .with(json)
        .try_init()
        .map_err(|_| LoggingError::AlreadyInstalled)?;
    Ok(path)
}

trait WithFilterFn<S>: tracing_subscriber::Layer<S> + Sized
where
    S: tracing::Subscriber,
{
    fn with_filter_fn(
        self,
        filter: EnvFilter,
    ) -> tracing_subscriber::filter::Filtered<Self, EnvFilter, S> {
        tracing_subscriber::Layer::with_filter(self, filter)
    }
}

impl<S: tracing::Subscriber, L: tracing_subscriber::Layer<S>> WithFilterFn<S> for L {}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    #[test]
    fn utc_timestamps_match_known_dates() {
        assert_eq!(utc_timestamp(UNIX_EPOCH), "19700101T000000Z");
        // 2026-12-14 09:19:46 UTC
        let t = UNIX_EPOCH + Duration::from_secs(1_797_239_986);
        assert_eq!(utc_timestamp(t), "20261214T091946Z");
        // Leap day 2024-02-29 12:00:00
        let t = UNIX_EPOCH + Duration::from_secs(1_709_208_000);
        assert_eq!(utc_timestamp(t), "20240229T120000Z");
    }
}
