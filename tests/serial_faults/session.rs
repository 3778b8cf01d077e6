//! Running the serial-fault scenario with the built executable, resetting
//! in each link fault's release (and, for a closed port, once on either
//! side of the reopen).

use std::time::{Duration, Instant};

use super::{Case, RELEASE_AFTER_S, end_s, link_faults, scenario, sim_tick, tick_of};
use crate::support::recorded::{Topics, read_topics};
use crate::support::teleop::write_scenario;
use crate::support::{self, TempSystem};

/// What the test saw of a reset it asked for in a link fault's release.
pub(super) struct ResetSeen {
    pub(super) ok: bool,
    /// Sim tick when it answered.
    pub(super) tick: u64,
    pub(super) text: String,
    /// A port closed and reopened: the reset asked for while it was closed
    /// (accepted?, sim tick, what it said), and the wall time from the
    /// reopen's tick until a reset was accepted.
    pub(super) while_closed: Option<(bool, u64, String)>,
    pub(super) wall_after_reopen: Option<Duration>,
}

/// Runs the scenario, resetting in each link fault's release.
pub(super) fn run(sys: &TempSystem, cases: &[Case]) -> (Topics, Vec<ResetSeen>) {
    let path = write_scenario(sys, "serial-faults", &scenario(cases));
    let record = sys.dir.join("serial-faults.mcap");
    let _turn = support::lockstep_system_turn();
    let started = Instant::now();
    let mut up = support::recorded::spawn_up(sys, Some(&path), Some(&record), &[]);
    let log_text = || support::recorded::up_log(sys);
    let mut resets = Vec::new();
    for c in link_faults(cases) {
        let release = tick_of(c.at_s + RELEASE_AFTER_S);
        let press = tick_of(c.at_s + c.press_after_s);
        let st = sys.wait_status(&format!("{}: the release", c.kind), |st| {
            sim_tick(st) >= release + 200
        });
        assert_eq!(
            st["system"]["state"], "fault",
            "{}: the link fault latched a system fault: {st:#}",
            c.kind
        );
        // A closed port: one reset while it is closed, then the rest
        // once the sim has reopened it.
        let mut while_closed = None;
        let mut reopened_at = None;
        if let Some(r) = c.reopen_after_s {
            let out = sys.reflex(&["reset"]);
            let tick = sys.status().map_or(0, |st| sim_tick(&st));
            let said = format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            while_closed = Some((out.status.success(), tick, said));
            let reopen = tick_of(c.at_s + r);
            sys.wait_status(&format!("{}: the reopen", c.kind), |st| {
                sim_tick(st) >= reopen
            });
            reopened_at = Some(Instant::now());
        }
        // A reset is refused while the fault condition persists (merlin-link
        // reports a link fault while nothing answers on the port, and for
        // 250 ms of wall time after its last report).
        let mut first_refusal = None;
        let (out, tick) = loop {
            let out = sys.reflex(&["reset"]);
            let tick = sys.status().map_or(0, |st| sim_tick(&st));
            if out.status.success() || tick + 100 >= press {
                break (out, tick);
            }
            first_refusal.get_or_insert_with(|| String::from_utf8_lossy(&out.stderr).into_owned());
            std::thread::sleep(Duration::from_millis(100));
        };
        let last = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let ok = out.status.success() && tick < press;
        resets.push(ResetSeen {
            ok,
            tick,
            // What refused it first (later ones may be past the release).
            text: first_refusal.unwrap_or(last),
            while_closed,
            wall_after_reopen: reopened_at.filter(|_| ok).map(|t| t.elapsed()),
        });
    }
    let code = support::recorded::wait_up(&mut up);
    assert_eq!(code, Some(1), "faults were latched: {}", log_text());
    eprintln!(
        "serial faults: {} s of simulated time in {:.1} s of wall time",
        end_s(cases),
        started.elapsed().as_secs_f64()
    );
    (read_topics(&record), resets)
}
