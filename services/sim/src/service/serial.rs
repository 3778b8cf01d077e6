//! The sim's side of the serial line in each tick: the host's states and
//! bytes in (the lockstep link contract), the servo's bytes out, and the
//! pty closed and reopened by faults.

use std::time::{Duration, Instant};

use reflex_runtime::ClockMode;
use reflex_runtime::harness::ServiceError;

use super::{BYTE_GUARD, READ_SLICE, SimService};

impl SimService {
    /// Consumes every available link state; a `seq` that does not grow or a
    /// byte count that shrinks means the peer restarted: its count rebases.
    pub(super) fn consume_states(&mut self) -> Result<(), ServiceError> {
        let Some((states, _)) = &mut self.link else {
            return Ok(());
        };
        let peer = &mut self.peer;
        states.drain(|s| {
            let (seq, tick, tx) = (s.header.seq, s.header.tick, s.host_tx_bytes);
            if let Some((last_seq, _, last_tx)) = peer.newest
                && (seq <= last_seq || tx < last_tx)
            {
                peer.read = 0;
                peer.restarts += 1;
                tracing::warn!(
                    seq,
                    tick,
                    host_tx_bytes = tx,
                    "merlin-link restarted or reopened the port: host byte count rebased to 0"
                );
            }
            peer.newest = Some((seq, tick, tx));
        })?;
        Ok(())
    }

    /// Lockstep: reads until `peer.read` reaches the newest state's count
    /// (or the buffer is full, or the guard expires); returns bytes read.
    pub(super) fn read_counted(&mut self, now_ns: u64) -> usize {
        let target = self.peer.newest.map_or(0, |(_, _, tx)| tx);
        let start = Instant::now();
        let mut got = 0;
        while self.peer.read < target && got < self.rx.len() && self.pty.is_open() {
            let need = (target - self.peer.read).min((self.rx.len() - got) as u64) as usize;
            match self
                .pty
                .read_within(&mut self.rx[got..got + need], READ_SLICE)
            {
                Ok(n) => {
                    got += n;
                    self.peer.read += n as u64;
                }
                Err(e) => {
                    if self.warn_io.ready(now_ns) {
                        tracing::warn!(error = %e, "reading the pty failed");
                    }
                    break;
                }
            }
            if self.peer.read < target && start.elapsed() > BYTE_GUARD {
                if self.warn_guard.ready(now_ns) {
                    tracing::warn!(
                        read = self.peer.read,
                        expected = target,
                        "host bytes did not arrive within 0.5 s; going on without them"
                    );
                }
                // Accept the loss rather than wait again on every tick.
                self.peer.read = target;
            }
        }
        got
    }

    /// Reads what the host has sent, without waiting.
    pub(super) fn read_now(&mut self, now_ns: u64) -> usize {
        if !self.pty.is_open() {
            return 0;
        }
        match self.pty.read_available(&mut self.rx) {
            Ok(n) => {
                self.peer.read += n as u64;
                n
            }
            Err(e) => {
                if self.warn_io.ready(now_ns) {
                    tracing::warn!(error = %e, "reading the pty failed");
                }
                0
            }
        }
    }

    /// A `reopen_port` fault: a new pty at the same link, then the servo
    /// sends again. What the host wrote to the old pty is gone with it, so
    /// its count is taken as read (the host's next count after it reopens
    /// starts from 0 and rebases it, see `consume_states`).
    pub(super) fn reopen_port(&mut self, tick: u64, now_ns: u64) {
        match self.pty.reopen() {
            Ok(()) => {
                self.world.port_reopened();
                self.peer.read = self.peer.newest.map_or(0, |(_, _, tx)| tx);
                tracing::warn!(
                    tick,
                    pty = %self.pty.slave_path().display(),
                    link = %self.pty.link_path().display(),
                    "serial fault over: the sim reopened the pty"
                );
            }
            Err(e) => {
                if self.warn_io.ready(now_ns) {
                    tracing::warn!(error = %e, "reopening the pty failed; trying again next tick");
                }
                self.faults.retry_reopen();
            }
        }
    }

    /// Writes the step's servo bytes (what the pty does not take is lost,
    /// as on a line nobody drains), then closes the port if the step asks.
    pub(super) fn write_servo_bytes(&mut self, tick: u64, now_ns: u64) {
        let tx = self.out.tx_bytes();
        if !tx.is_empty() {
            let written = if self.pty.is_open() {
                let wait = match self.clock {
                    ClockMode::Lockstep => BYTE_GUARD,
                    ClockMode::Realtime => Duration::ZERO,
                };
                match self.pty.write_within(tx, wait) {
                    Ok(w) => w,
                    Err(e) => {
                        if self.warn_io.ready(now_ns) {
                            tracing::warn!(error = %e, "writing the pty failed");
                        }
                        0
                    }
                }
            } else {
                0
            };
            self.servo_tx += written as u64;
            let lost = (tx.len() - written) as u64;
            if lost > 0 {
                self.tx_lost += lost;
                if self.pty.is_open() && self.warn_tx.ready(now_ns) {
                    tracing::warn!(
                        lost_total = self.tx_lost,
                        "the pty did not take every servo byte (nobody reading it?)"
                    );
                }
            }
        }
        if self.out.close_port && self.pty.is_open() {
            self.pty.close();
            tracing::warn!(
                tick,
                link = %self.pty.link_path().display(),
                "serial fault: the sim closed the pty (the arm holds by its command timeout)"
            );
        }
    }
}
