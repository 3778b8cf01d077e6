//! `reflex up` on a terminal: one live line (simulated time, system state,
//! slave contact force, force at the hand) redrawn in place, with the
//! warnings and errors of every process printed above it; and the observer
//! that feeds it and the end-of-run summary from inside the supervisor.

use std::io::Write as _;
use std::sync::Arc;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use reflex_msgs::{SimTruth, SystemMode};
use reflex_supervisor::RunObserver;
use reflex_supervisor::process::LineWriter;
use reflex_supervisor::state::{SystemStateMachine, mode_name};
use tracing_subscriber::fmt::writer::BoxMakeWriter;

use crate::summary::ForceTrack;

/// The line is redrawn at most this often (a terminal needs no more).
const REDRAW: Duration = Duration::from_millis(100);

/// The live line, for the parts that are known.
pub fn progress_line(
    sim_time_s: Option<f64>,
    mode: SystemMode,
    fault: Option<&str>,
    contact_n: Option<f64>,
    hand_n: Option<f64>,
) -> String {
    let time = sim_time_s.map_or("t -".to_string(), |t| format!("t {t:7.2} s"));
    let state = match (mode, fault) {
        (SystemMode::Fault, Some(f)) => format!("fault ({f})"),
        _ => mode_name(mode).to_string(),
    };
    let force = |label: &str, f: Option<f64>| match f {
        Some(f) => format!("{label} {f:6.2} N"),
        None => format!("{label} -"),
    };
    let mut line = format!("{time} | {state:<8} | {}", force("contact", contact_n));
    if let Some(h) = hand_n {
        line.push_str(&format!(" | {}", force("hand", Some(h))));
    }
    line
}

/// The live line on stderr; everything else written to the terminal goes
/// through it, so that the line stays below and intact.
#[derive(Clone)]
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    /// A line on stderr (only call this when stderr is a terminal).
    pub fn start() -> Self {
        let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
        bar.set_style(ProgressStyle::with_template("{msg}").unwrap_or_else(|_| {
            // The template is a constant; its parse cannot fail, but a
            // default style is as good as a panic-free fallback.
            ProgressStyle::default_spinner()
        }));
        bar.set_message("starting…");
        Self { bar }
    }

    /// Show `line` (drawn at the bar's own rate).
    pub fn show(&self, line: String) {
        self.bar.set_message(line);
    }

    /// Write `bytes` to stderr above the line.
    fn write_above(&self, bytes: &[u8]) {
        self.bar.suspend(|| {
            // A terminal that went away leaves nothing to tell.
            let _ = std::io::stderr().write_all(bytes);
        });
    }

    /// For the services' forwarded stderr lines.
    pub fn line_writer(&self) -> LineWriter {
        let me = self.clone();
        Arc::new(move |line: &[u8]| me.write_above(line))
    }

    /// For this process's own tracing output.
    pub fn log_writer(&self) -> BoxMakeWriter {
        let me = self.clone();
        BoxMakeWriter::new(move || Above(me.clone()))
    }

    /// Remove the line (before the summary is printed).
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// One tracing event's text, written above the progress line.
struct Above(Progress);

impl std::io::Write for Above {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write_above(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// What `reflex up` watches of its run: the forces for the summary, and the
/// live line when there is a terminal.
pub struct UpObserver {
    /// Contact and hand force over the run.
    pub forces: ForceTrack,
    progress: Option<Progress>,
    /// The base tick period, s: sim time is tick × period in either clock.
    tick_s: f64,
    has_master: bool,
    last_tick: Option<u64>,
    next_draw: Instant,
}

impl UpObserver {
    /// `tick_s`: the system's base period; `has_master`: the run has a hand
    /// at the master (its force is shown).
    pub fn new(progress: Option<Progress>, tick_s: f64, has_master: bool) -> Self {
        Self {
            forces: ForceTrack::default(),
            progress,
            tick_s,
            has_master,
            last_tick: None,
            next_draw: Instant::now(),
        }
    }
}

impl RunObserver for UpObserver {
    fn truth(&mut self, t: &SimTruth) {
        // tick × period rather than stamp_ns: the same simulated time in
        // lockstep and realtime (where stamps are the monotonic clock).
        let stamp_ns = (t.header.tick as f64 * self.tick_s * 1e9).round() as u64;
        self.forces
            .push(stamp_ns, t.contact_wrench_crf.force, t.hand_wrench.force);
        self.last_tick = Some(t.header.tick);
    }

    fn round(&mut self, system: &SystemStateMachine) {
        let Some(progress) = &self.progress else {
            return;
        };
        let now = Instant::now();
        if now < self.next_draw {
            return;
        }
        self.next_draw = now + REDRAW;
        let latest = self.forces.latest();
        let line = progress_line(
            self.last_tick.map(|k| k as f64 * self.tick_s),
            system.mode(),
            system.fault(),
            latest.map(|l| l.1),
            if self.has_master {
                Some(latest.map_or(0.0, |l| l.2))
            } else {
                None
            },
        );
        progress.show(line);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_shows_what_is_known() {
        assert_eq!(
            progress_line(
                Some(3.4567),
                SystemMode::Engaged,
                None,
                Some(19.81),
                Some(9.9)
            ),
            "t    3.46 s | engaged  | contact  19.81 N | hand   9.90 N"
        );
        assert_eq!(
            progress_line(None, SystemMode::Disabled, None, None, None),
            "t - | disabled | contact -"
        );
        let line = progress_line(
            Some(1.0),
            SystemMode::Fault,
            Some("service sim exited"),
            Some(0.0),
            None,
        );
        assert!(line.contains("fault (service sim exited)"), "{line}");
        assert!(!line.contains("hand"), "{line}");
    }
}
