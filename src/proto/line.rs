//! A fixed-capacity line assembler shared by the text decoders (Teensy text variant, scales).
//!
//! Bytes go in one at a time; complete lines come out as borrowed slices. A line ends at LF or
//! CR, so LF, CR LF and bare CR terminators all work; empty lines (the LF of a CR LF pair) are
//! skipped. A line longer than the capacity is dropped whole and reported once, at its end, with
//! its length: the decoders count those bytes as dropped rather than parse a truncated line.

/// What one byte completed, if anything.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum LineEvent<'a> {
    /// A complete line without its terminator.
    Line(&'a [u8]),
    /// A line that did not fit; `len` bytes (terminator excluded) were dropped.
    Overlong { len: usize },
}

/// Line assembler with room for `N` bytes; never allocates.
#[derive(Debug, Clone)]
pub(crate) struct LineBuffer<const N: usize> {
    buf: [u8; N],
    /// Bytes of the current line held in `buf`; `0..=N`.
    len: usize,
    /// Total bytes of the current line seen so far (exceeds `len` once the line overflowed).
    seen: usize,
}

impl<const N: usize> LineBuffer<N> {
    pub(crate) const fn new() -> Self {
        LineBuffer {
            buf: [0; N],
            len: 0,
            seen: 0,
        }
    }

    /// Forget any partial line.
    pub(crate) fn clear(&mut self) {
        self.len = 0;
        self.seen = 0;
    }

    /// Bytes of the current, unfinished line.
    pub(crate) fn pending(&self) -> usize {
        self.seen
    }

    /// Take one byte; returns an event when it ended a non-empty line.
    pub(crate) fn push(&mut self, byte: u8) -> Option<LineEvent<'_>> {
        if byte == b'\n' || byte == b'\r' {
            let seen = self.seen;
            let len = self.len;
            self.clear();
            return match seen {
                0 => None,
                _ if seen > len => Some(LineEvent::Overlong { len: seen }),
                _ => Some(LineEvent::Line(&self.buf[..len])),
            };
        }
        self.seen = self.seen.saturating_add(1);
        if self.seen <= N {
            // Not overflowed yet, so `len == seen - 1 < N`.
            self.buf[self.len] = byte;
            self.len += 1;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines<const N: usize>(b: &mut LineBuffer<N>, input: &[u8]) -> Vec<Result<Vec<u8>, usize>> {
        let mut out = Vec::new();
        for &x in input {
            match b.push(x) {
                Some(LineEvent::Line(l)) => out.push(Ok(l.to_vec())),
                Some(LineEvent::Overlong { len }) => out.push(Err(len)),
                None => {}
            }
        }
        out
    }

    #[test]
    fn terminators_and_empty_lines() {
        let mut b = LineBuffer::<8>::new();
        let got = lines(&mut b, b"ab\r\ncd\n\nef\rgh");
        assert_eq!(
            got,
            vec![Ok(b"ab".to_vec()), Ok(b"cd".to_vec()), Ok(b"ef".to_vec())]
        );
        assert_eq!(b.pending(), 2);
    }

    #[test]
    fn overlong_line_is_dropped_whole_and_next_line_survives() {
        let mut b = LineBuffer::<4>::new();
        let got = lines(&mut b, b"abcd\nabcdefg\r\nxy\n");
        assert_eq!(got, vec![Ok(b"abcd".to_vec()), Err(7), Ok(b"xy".to_vec())]);
    }
}
