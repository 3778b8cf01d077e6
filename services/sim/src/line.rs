//! One direction of an 8N1 serial line at a fixed baud rate: bytes enter a
//! queue and leave it no faster than the line carries them. Each byte takes
//! 10 bit times; a byte queued at time t onto an idle line is complete at
//! t + 10/baud, and bytes queued behind it follow back to back.
//!
//! Time is kept exactly, in units of ns × baud (u128), so no rounding
//! accumulates and runs are bit-identical.

use reflex_merlin_proto::BITS_PER_BYTE_8N1;

/// Bytes the queue holds (a UART FIFO plus driver buffer). More is refused
/// and counted as overflow.
pub const LINE_QUEUE_BYTES: usize = 2048;

// A scenario's largest `garbage` fault must fit the servo's output queue.
const _: () = assert!(reflex_scenario::world::MAX_GARBAGE_BYTES <= LINE_QUEUE_BYTES);

/// One direction of the line.
#[derive(Clone, Debug)]
pub struct SerialLine {
    baud: u32,
    bytes: [u8; LINE_QUEUE_BYTES],
    /// Time each queued byte was handed to the line, ns.
    queued_at: [u64; LINE_QUEUE_BYTES],
    head: usize,
    len: usize,
    /// Completion time of the last byte sent, ns × baud.
    free_at: u128,
    overflow_bytes: u64,
    sent_bytes: u64,
}

impl SerialLine {
    /// An idle line at `baud` (must be > 0; the caller validates).
    pub fn new(baud: u32) -> Self {
        Self {
            baud: baud.max(1),
            bytes: [0; LINE_QUEUE_BYTES],
            queued_at: [0; LINE_QUEUE_BYTES],
            head: 0,
            len: 0,
            free_at: 0,
            overflow_bytes: 0,
            sent_bytes: 0,
        }
    }

    /// The line's baud rate.
    pub fn baud(&self) -> u32 {
        self.baud
    }

    /// Time one byte occupies the line, ns (fractional).
    pub fn byte_time_ns(&self) -> f64 {
        f64::from(BITS_PER_BYTE_8N1) * 1e9 / f64::from(self.baud)
    }

    /// Bytes waiting to go out.
    pub fn backlog(&self) -> usize {
        self.len
    }

    /// Bytes refused because the queue was full.
    pub fn overflow_bytes(&self) -> u64 {
        self.overflow_bytes
    }

    /// Bytes that have left the line.
    pub fn sent_bytes(&self) -> u64 {
        self.sent_bytes
    }

    /// Queues `data` at time `now_ns`; returns how many bytes fitted.
    pub fn push(&mut self, data: &[u8], now_ns: u64) -> usize {
        let room = LINE_QUEUE_BYTES - self.len;
        let n = data.len().min(room);
        for &b in &data[..n] {
            let at = (self.head + self.len) % LINE_QUEUE_BYTES;
            self.bytes[at] = b;
            self.queued_at[at] = now_ns;
            self.len += 1;
        }
        self.overflow_bytes += (data.len() - n) as u64;
        n
    }

    /// Removes the bytes completely transmitted by `now_ns` into `out`
    /// (at most `out.len()`); returns how many. Bytes that do not fit stay
    /// queued and leave on a later call, their timing unchanged.
    pub fn pop_due(&mut self, now_ns: u64, out: &mut [u8]) -> usize {
        let now = u128::from(now_ns) * u128::from(self.baud);
        let byte = u128::from(BITS_PER_BYTE_8N1) * 1_000_000_000;
        let mut n = 0;
        while self.len > 0 && n < out.len() {
            let queued = u128::from(self.queued_at[self.head]) * u128::from(self.baud);
            let done = self.free_at.max(queued) + byte;
            if done > now {
                break;
            }
            out[n] = self.bytes[self.head];
            n += 1;
            self.free_at = done;
            self.head = (self.head + 1) % LINE_QUEUE_BYTES;
            self.len -= 1;
        }
        self.sent_bytes += n as u64;
        n
    }

    /// Drops everything queued (a closed port).
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_leave_at_the_baud_rate() {
        // 115 200 baud: 86.805 µs per byte, a 41-byte JointState 3.559 ms.
        let mut line = SerialLine::new(115_200);
        let frame = [0x55u8; 41];
        assert_eq!(line.push(&frame, 1_000_000), 41);
        let mut out = [0u8; 64];
        let mut total = 0;
        let mut done_at = None;
        for t_us in 1000..6000u64 {
            let n = line.pop_due(t_us * 1000, &mut out);
            total += n;
            if total == 41 && done_at.is_none() {
                done_at = Some(t_us);
            }
        }
        assert_eq!(total, 41);
        // Last byte completes at 1 ms + 41 × 86.806 µs = 4.559027 ms.
        assert_eq!(done_at, Some(4560));
        assert_eq!(line.backlog(), 0);
    }

    #[test]
    fn idle_line_does_not_bank_time() {
        let mut line = SerialLine::new(115_200);
        let mut out = [0u8; 64];
        assert_eq!(line.pop_due(10_000_000, &mut out), 0);
        line.push(&[1, 2, 3], 10_000_000);
        // Nothing is complete before one byte time after queuing.
        assert_eq!(line.pop_due(10_000_000 + 86_000, &mut out), 0);
        assert_eq!(line.pop_due(10_000_000 + 87_000, &mut out), 1);
        assert_eq!(line.pop_due(10_000_000 + 174_000, &mut out), 1);
        assert_eq!(line.pop_due(10_000_000 + 260_000, &mut out), 0);
        assert_eq!(line.pop_due(10_000_000 + 261_000, &mut out), 1);
        assert_eq!(&out[..1], &[3]);
    }

    #[test]
    fn overflow_is_counted() {
        let mut line = SerialLine::new(9600);
        let big = [7u8; LINE_QUEUE_BYTES + 10];
        assert_eq!(line.push(&big, 0), LINE_QUEUE_BYTES);
        assert_eq!(line.overflow_bytes(), 10);
    }
}
