//! What the recording must show for one fault: an absorbed one leaves the
//! link and the contact as they were; a closed port reopened comes back.

use super::session::ResetSeen;
use super::{ABSORBED_EVERY_S, Case, DT, LINK_DOWN, LINK_FAULT, REOPEN_BOUND, t_of, tick_of};
use reflex_logger::decoded::{SimTruth, SlaveState};
use reflex_logger::events::SystemEvent;

/// Mean true contact force along z over ticks `from..to`, N.
pub(super) fn mean_fz(truth: &[SimTruth], from: u64, to: u64) -> f64 {
    let w: Vec<f64> = truth
        .iter()
        .filter(|s| (from..to).contains(&s.header.tick))
        .map(|s| s.contact_wrench_crf.force[2])
        .collect();
    assert!(!w.is_empty(), "no truth in ticks {from}..{to}");
    w.iter().sum::<f64>() / w.len() as f64
}

/// The system's fault events stamped in `[t0, t1)` (simulated time).
pub(super) fn faults_between(events: &[SystemEvent], t0: f64, t1: f64) -> Vec<&SystemEvent> {
    events
        .iter()
        .filter(|e| e.kind == "fault" && (t0..t1).contains(&t_of(e)))
        .collect()
}

/// A closed port reopened: the reset asked for while it was closed was
/// refused naming the link, the servo streams to the host again within
/// [`REOPEN_BOUND`] of the reopen, and a reset after it was accepted before
/// the press. What it measured, as text.
pub(super) fn reopened(
    k: &str,
    c: &Case,
    reopen_after_s: f64,
    states: &[SlaveState],
    reset: &ResetSeen,
    press: u64,
) -> String {
    let reopen = tick_of(c.at_s + reopen_after_s);
    let (closed_ok, closed_tick, closed_text) =
        reset.while_closed.as_ref().expect("a reset while closed");
    assert!(
        *closed_tick < reopen,
        "{k}: the reset meant for the closed port came at sim tick {closed_tick}, after the \
         reopen at {reopen}"
    );
    assert!(
        !closed_ok && closed_text.contains("Merlin"),
        "{k}: a reset while the port is closed is refused naming the link: {closed_text}"
    );
    // Down from the failure until the reopen, streaming again after it.
    let at = tick_of(c.at_s);
    assert!(
        states
            .iter()
            .filter(|s| (at + 5..reopen).contains(&s.header.tick))
            .all(|s| s.status & LINK_DOWN != 0),
        "{k}: the link was up while the port was closed"
    );
    let back = states
        .iter()
        .find(|s| s.header.tick >= reopen && s.status & LINK_DOWN == 0)
        .unwrap_or_else(|| panic!("{k}: the link never came back after the reopen"))
        .header
        .tick;
    let up_ms = back - reopen;
    assert!(
        up_ms <= REOPEN_BOUND,
        "{k}: streaming again {up_ms} ms after the reopen (bound {REOPEN_BOUND} ms)"
    );
    assert!(
        reset.tick >= reopen && reset.tick < press,
        "{k}: the reset after the reopen at sim tick {} (reopen {reopen}, press {press})",
        reset.tick
    );
    format!(
        "reset refused while closed (sim tick {closed_tick}: {:?}); reopened at {:.2} s, \
         streaming again {up_ms} ms (sim) after (bound {REOPEN_BOUND} ms), reset accepted \
         {} ms (sim) after the reopen ({:.0} ms wall after the test saw it)",
        closed_text.trim(),
        reopen as f64 * DT,
        reset.tick - reopen,
        reset
            .wall_after_reopen
            .map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
    )
}

/// An absorbed fault: no link fault, no system fault, the contact force at
/// its level (mean over the 300 ms after within 5 % of the 300 ms before).
pub(super) fn absorbed(
    k: &str,
    c: &Case,
    states: &[SlaveState],
    truth: &[SimTruth],
    events: &[SystemEvent],
) -> (String, String) {
    let at = tick_of(c.at_s);
    let window = at..at + tick_of(ABSORBED_EVERY_S);
    assert!(
        states
            .iter()
            .filter(|s| window.contains(&s.header.tick))
            .all(|s| s.status & (LINK_DOWN | LINK_FAULT) == 0),
        "{k}: the link faulted"
    );
    let faults = faults_between(events, c.at_s - 1e-6, c.at_s + ABSORBED_EVERY_S);
    assert!(faults.is_empty(), "{k}: a system fault: {faults:#?}");
    let before = mean_fz(truth, at - 300, at);
    let after = mean_fz(truth, at, at + 300);
    assert!(
        (after - before).abs() <= 0.05 * before,
        "{k}: contact force {before:.3} N before, {after:.3} N after"
    );
    (
        "no fault, link up".into(),
        format!("contact Fz {before:.3} N before, {after:.3} N after"),
    )
}
