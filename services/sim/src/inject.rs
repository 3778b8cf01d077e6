//! Applies the scenario's `[[world.faults]]` to the world at their ticks:
//! serial and e-stop faults through the servo CPU's injection hooks, JR3
//! faults through the board's delivery ([`Jr3Board`]). Pure (no I/O): the
//! shell calls [`FaultPlan::apply_due`] before every step, closes the port
//! when the step reports `close_port`, opens a new one when
//! [`FaultPlan::take_reopen`] says so (then tells the world), and publishes what
//! [`FaultPlan::deliver_jr3`] makes of the step's JR3 reading.

use crate::jr3_model::{Jr3Board, Jr3Fault, Jr3FaultLength, Jr3Reading};
use crate::line::LINE_QUEUE_BYTES;
use crate::rng::NoiseRng;
use crate::world::SlaveWorld;
use reflex_scenario::world::{FaultConfig, FaultKind};

/// Mixed into the world seed so the garbage stream differs from the JR3 noise.
const GARBAGE_STREAM: u64 = 0x6761_7262_6167_6521;

/// The fault script, ordered by tick.
#[derive(Clone, Debug)]
pub struct FaultPlan {
    /// (tick, fault), sorted by tick, file order kept within a tick.
    faults: Vec<(u64, FaultKind)>,
    next: usize,
    rng: NoiseRng,
    jr3: Jr3Board,
    /// A `reopen_port` came due and the shell has not reopened the port yet.
    reopen_due: bool,
}

impl FaultPlan {
    /// The plan of `faults` for a world whose servo period is `period_ns`;
    /// garbage bytes come from a stream fixed by `seed`.
    pub fn new(faults: &[FaultConfig], period_ns: u64, seed: u64) -> Self {
        let mut list: Vec<(u64, FaultKind)> =
            faults.iter().map(|f| (f.tick(period_ns), f.kind)).collect();
        list.sort_by_key(|&(tick, _)| tick); // stable: file order within a tick
        Self {
            faults: list,
            next: 0,
            rng: NoiseRng::new(seed ^ GARBAGE_STREAM),
            jr3: Jr3Board::new(),
            reopen_due: false,
        }
    }

    /// The faults and their ticks, in order of application.
    pub fn schedule(&self) -> &[(u64, FaultKind)] {
        &self.faults
    }

    /// Faults not yet applied.
    pub fn pending(&self) -> usize {
        self.faults.len() - self.next
    }

    /// Applies every fault due by the world's next tick (`tick_count()`),
    /// calling `applied(tick, kind)` for each; returns how many. Faults
    /// whose tick has passed already (a realtime skip) are applied late
    /// rather than lost. No allocation.
    pub fn apply_due(
        &mut self,
        world: &mut SlaveWorld,
        mut applied: impl FnMut(u64, FaultKind),
    ) -> usize {
        let now = world.tick_count();
        let mut n = 0;
        while let Some(&(tick, kind)) = self.faults.get(self.next) {
            if tick > now {
                break;
            }
            self.next += 1;
            n += 1;
            let cpu = world.servo_cpu_mut();
            match kind {
                FaultKind::Garbage { bytes } => {
                    let mut buf = [0u8; LINE_QUEUE_BYTES];
                    let bytes = bytes.min(LINE_QUEUE_BYTES);
                    for b in &mut buf[..bytes] {
                        *b = garbage_byte(&mut self.rng);
                    }
                    cpu.inject_tx_garbage(&buf[..bytes]);
                }
                FaultKind::DropTx { bytes } => cpu.drop_tx_bytes(bytes),
                FaultKind::DropRx { bytes } => cpu.drop_rx_bytes(bytes),
                FaultKind::ClosePort => {
                    self.reopen_due = false;
                    cpu.request_port_close();
                }
                // The shell opens the pty (I/O), then calls `port_reopened`.
                FaultKind::ReopenPort => self.reopen_due = cpu.port_close_requested(),
                FaultKind::Estop => cpu.set_estop(true),
                FaultKind::EstopRelease => cpu.set_estop(false),
                FaultKind::Jr3Nan { samples } => {
                    self.jr3
                        .start(Jr3Fault::Nan, Jr3FaultLength::Samples(samples));
                }
                FaultKind::Jr3Saturate { samples } => {
                    self.jr3
                        .start(Jr3Fault::Saturate, Jr3FaultLength::Samples(samples));
                }
                FaultKind::Jr3Stuck { samples } => {
                    self.jr3
                        .start(Jr3Fault::Stuck, Jr3FaultLength::Samples(samples));
                }
                FaultKind::Jr3Silent { duration_ns } => self.jr3.start(
                    Jr3Fault::Silent,
                    duration_ns.map_or(Jr3FaultLength::ForGood, Jr3FaultLength::Duration),
                ),
            }
            applied(tick, kind);
        }
        n
    }

    /// True once when a `reopen_port` is due: the shell opens a new port
    /// and then calls `SlaveWorld::port_reopened`. When opening fails, it
    /// calls [`Self::retry_reopen`] to be asked again on the next tick.
    pub fn take_reopen(&mut self) -> bool {
        std::mem::take(&mut self.reopen_due)
    }

    /// The reopen failed: ask again on the next tick.
    pub fn retry_reopen(&mut self) {
        self.reopen_due = true;
    }

    /// The JR3 sample the board delivers for the step's `reading`, taken at
    /// `stamp_ns`, and the stamp it carries: the reading itself unless a
    /// `jr3_*` fault is in force. `count_limit`: the calibration's rail.
    pub fn deliver_jr3(
        &mut self,
        reading: &Jr3Reading,
        stamp_ns: u64,
        count_limit: i32,
    ) -> (Jr3Reading, u64) {
        self.jr3.deliver(reading, stamp_ns, count_limit)
    }

    /// The JR3 fault in force, if any.
    pub fn jr3_fault(&self) -> Option<Jr3Fault> {
        self.jr3.fault()
    }
}

/// One garbage byte: zero one time in eight (a false frame delimiter far
/// more often than uniform bytes would give), else uniform.
fn garbage_byte(rng: &mut NoiseRng) -> u8 {
    let r = rng.next_u64();
    if r & 7 == 0 { 0 } else { (r >> 32) as u8 }
}
