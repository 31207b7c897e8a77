//! Lines out of a byte stream: the control channel's framing. Bytes arrive in whatever pieces
//! the transport delivers (a read may end inside a line, or inside a UTF-8 character); a line
//! ends at `\n`. A line longer than [`MAX_LINE`] is refused as soon as it is known to be too
//! long, without waiting for (or buffering) the rest of it.

use teleop_protocol::control::MAX_LINE;

/// What the bytes so far hold next.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Framed {
    /// A whole line, without its `\n` (and without a `\r` before it).
    Line(String),
    /// A whole line that is not UTF-8.
    NotUtf8,
    /// A line already longer than [`MAX_LINE`] bytes: the stream cannot be read further.
    TooLong(usize),
}

/// Buffers a stream's bytes until its lines are whole.
#[derive(Clone, Debug, Default)]
pub struct LineBuffer {
    pending: Vec<u8>,
    /// Set once a line was too long: nothing after it is a line.
    broken: bool,
}

impl LineBuffer {
    /// Takes `bytes` and hands every line they complete to `out`, in order. After a
    /// [`Framed::TooLong`], nothing more is framed.
    pub fn push(&mut self, mut bytes: &[u8], mut out: impl FnMut(Framed)) {
        while !self.broken && !bytes.is_empty() {
            let Some(end) = bytes.iter().position(|&b| b == b'\n') else {
                self.pending.extend_from_slice(bytes);
                if self.pending.len() > MAX_LINE {
                    self.broken = true;
                    out(Framed::TooLong(self.pending.len()));
                    self.pending = Vec::new();
                }
                return;
            };
            let (line, rest) = bytes.split_at(end);
            bytes = &rest[1..];
            if self.pending.len() + line.len() > MAX_LINE {
                self.broken = true;
                out(Framed::TooLong(self.pending.len() + line.len()));
                self.pending = Vec::new();
                return;
            }
            self.pending.extend_from_slice(line);
            let mut whole = std::mem::take(&mut self.pending);
            if whole.last() == Some(&b'\r') {
                whole.pop();
            }
            out(match String::from_utf8(whole) {
                Ok(s) => Framed::Line(s),
                Err(_) => Framed::NotUtf8,
            });
        }
    }

    /// Bytes of an unfinished line held.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frame(chunks: &[&[u8]]) -> Vec<Framed> {
        let mut b = LineBuffer::default();
        let mut out = Vec::new();
        for c in chunks {
            b.push(c, |f| out.push(f));
        }
        out
    }

    #[test]
    fn lines_split_anywhere_come_out_whole_and_in_order() {
        let euro = "€".as_bytes();
        let got = frame(&[b"{\"a\":1}\n{\"b", b"\":2}\r\n", &euro[..1], &euro[1..], b"\n", &[0xff, b'\n']]);
        assert_eq!(
            got,
            vec![
                Framed::Line("{\"a\":1}".into()),
                Framed::Line("{\"b\":2}".into()),
                Framed::Line("€".into()),
                Framed::NotUtf8
            ]
        );
    }

    #[test]
    fn a_line_too_long_is_refused_before_its_end_and_nothing_after_it_is_framed() {
        let mut b = LineBuffer::default();
        let mut out = Vec::new();
        let chunk = vec![0xffu8; 8192];
        let mut pushed = 0;
        while out.is_empty() {
            b.push(&chunk, |f| out.push(f));
            pushed += chunk.len();
            assert!(pushed <= MAX_LINE + chunk.len(), "not refused at the limit");
        }
        assert!(matches!(out[..], [Framed::TooLong(n)] if n > MAX_LINE));
        assert_eq!(b.pending(), 0, "the line's bytes are not kept");
        b.push(b"\n{\"type\":\"leave\"}\n", |f| out.push(f));
        assert_eq!(out.len(), 1, "the rest of a refused line is never read as lines");
        // Exactly MAX_LINE bytes is a line.
        let mut line = vec![b'x'; MAX_LINE];
        line.push(b'\n');
        assert!(matches!(frame(&[&line])[..], [Framed::Line(ref s)] if s.len() == MAX_LINE));
    }

    proptest! {
        #[test]
        fn any_split_of_a_stream_frames_the_same(text in "[a-z€\n]{0,200}", cuts in proptest::collection::vec(0usize..200, 0..8)) {
            let bytes = text.as_bytes();
            let mut at: Vec<usize> = cuts.into_iter().map(|c| c.min(bytes.len())).collect();
            at.sort();
            let mut pieces = Vec::new();
            let mut from = 0;
            for c in at {
                pieces.push(&bytes[from..c]);
                from = c;
            }
            pieces.push(&bytes[from..]);
            prop_assert_eq!(frame(&pieces), frame(&[bytes]));
        }
    }
}
