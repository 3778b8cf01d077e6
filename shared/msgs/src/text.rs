//! Fixed-capacity UTF-8 text that can live in shared memory.

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;

/// UTF-8 text of at most `N` bytes, stored inline (`len` + bytes) so it can be
/// part of a `#[repr(C)]` sample. Writing longer text truncates it at the last
/// character boundary that fits, so the content is always valid UTF-8.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct FixedText<const N: usize> {
    len: u32,
    bytes: [u8; N],
}

impl<const N: usize> FixedText<N> {
    /// Capacity in bytes.
    pub const CAPACITY: usize = N;

    /// Empty text.
    pub const fn new() -> Self {
        Self {
            len: 0,
            bytes: [0; N],
        }
    }

    /// Text holding `s`, truncated to the capacity on a character boundary.
    pub fn from_str_truncating(s: &str) -> Self {
        let mut text = Self::new();
        text.set(s);
        text
    }

    /// Replaces the content with `s` (truncating). Returns `true` when all of
    /// `s` fitted.
    pub fn set(&mut self, s: &str) -> bool {
        self.clear();
        self.push_str(s)
    }

    /// Appends as much of `s` as fits (on a character boundary). Returns
    /// `true` when all of `s` fitted.
    pub fn push_str(&mut self, s: &str) -> bool {
        let used = self.len();
        let room = N - used;
        let take = floor_char_boundary(s, room);
        self.bytes[used..used + take].copy_from_slice(&s.as_bytes()[..take]);
        // `used + take <= N`, and every N used for samples is far below u32::MAX.
        self.len = (used + take) as u32;
        take == s.len()
    }

    /// Empties the text.
    pub fn clear(&mut self) {
        self.len = 0;
        self.bytes = [0; N];
    }

    /// Length in bytes.
    pub fn len(&self) -> usize {
        (self.len as usize).min(N)
    }

    /// True when no text is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The text. Content received from another process is validated: bytes
    /// after the first invalid UTF-8 sequence are not returned.
    pub fn as_str(&self) -> &str {
        let raw = &self.bytes[..self.len()];
        match core::str::from_utf8(raw) {
            Ok(s) => s,
            // The prefix up to `valid_up_to` is valid UTF-8 by definition.
            Err(e) => core::str::from_utf8(&raw[..e.valid_up_to()]).unwrap_or(""),
        }
    }
}

/// Largest `i <= max` such that `s[..i]` ends on a character boundary.
fn floor_char_boundary(s: &str, max: usize) -> usize {
    if max >= s.len() {
        return s.len();
    }
    let mut i = max;
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

impl<const N: usize> Default for FixedText<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> fmt::Debug for FixedText<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl<const N: usize> fmt::Display for FixedText<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `write!` into a `FixedText` without allocating; text that does not fit is
/// silently truncated (a fault reason is still useful when cut short).
impl<const N: usize> fmt::Write for FixedText<N> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.push_str(s);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::fmt::Write;

    #[test]
    fn short_text_round_trips() {
        let t = FixedText::<16>::from_str_truncating("deadman");
        assert_eq!(t.as_str(), "deadman");
        assert_eq!(t.len(), 7);
        assert!(!t.is_empty());
    }

    #[test]
    fn truncates_on_utf8_boundary() {
        // "ü" is two bytes: "aü" is 3 bytes, capacity 2 must drop the whole "ü".
        let mut t = FixedText::<2>::new();
        assert!(!t.set("aü"));
        assert_eq!(t.as_str(), "a");
        // "€" is three bytes; 4 bytes of "€€" holds exactly one.
        let t = FixedText::<4>::from_str_truncating("€€");
        assert_eq!(t.as_str(), "€");
        assert_eq!(t.len(), 3);
    }

    #[test]
    fn exact_fit_is_complete() {
        let mut t = FixedText::<3>::new();
        assert!(t.set("abc"));
        assert_eq!(t.as_str(), "abc");
        assert!(!t.push_str("d"));
        assert_eq!(t.as_str(), "abc");
    }

    #[test]
    fn write_macro_appends_and_truncates() {
        let mut t = FixedText::<12>::new();
        let service = "jr3";
        write!(t, "svc {service} late {}", 42).unwrap();
        assert_eq!(t.as_str(), "svc jr3 late");
    }

    #[test]
    fn corrupt_bytes_yield_valid_prefix() {
        let mut t = FixedText::<8>::from_str_truncating("abcd");
        t.bytes[2] = 0xff;
        assert_eq!(t.as_str(), "ab");
        t.len = 1000;
        assert_eq!(t.len(), 8);
    }
}
