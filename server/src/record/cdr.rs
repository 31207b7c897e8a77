//! Plain little-endian CDR (XCDR1), the wire format ROS 2 puts in MCAP `cdr` channels.
//!
//! Written by hand rather than through a serde format: the tick message is a fixed layout of
//! primitives and fixed arrays, and owning the few lines that place each byte keeps the file
//! format independent of a third-party crate's choices (and easy to audit against the spec).
//!
//! Layout rules implemented: a 4-byte encapsulation header `00 01 00 00` (CDR, little-endian,
//! no options), then each primitive aligned to its own size, measured from the first byte
//! after the header; fixed-size arrays are their elements back to back, with no length.

/// Encapsulation header for plain CDR, little-endian.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload could not be decoded. Offsets count from the start of the payload (header
/// included), so they can be matched against a hex dump of the message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("payload of {len} bytes is too short for the 4-byte CDR encapsulation header")]
    NoHeader { len: usize },
    #[error("unsupported CDR encapsulation {0:02x?} (only plain little-endian CDR, 00 01, is read)")]
    Encapsulation([u8; 2]),
    #[error("payload ends at byte {len} but a {what} needs bytes {at}..{end}")]
    Truncated { what: &'static str, at: usize, end: usize, len: usize },
    #[error("byte {at} holds {value} where a bool (0 or 1) was expected")]
    BadBool { at: usize, value: u8 },
    #[error("{extra} bytes left over after the message (a different message layout?)")]
    TrailingBytes { extra: usize },
}

/// Appends CDR primitives to a buffer that starts with the encapsulation header.
pub struct Writer<'a> {
    buf: &'a mut Vec<u8>,
    /// Where the payload (after the header) starts in `buf`, so that a reused buffer with
    /// leading bytes still aligns correctly.
    origin: usize,
}

impl<'a> Writer<'a> {
    /// Starts a message at the end of `buf` (normally an empty, reused buffer).
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.extend_from_slice(&HEADER_LE);
        let origin = buf.len();
        Self { buf, origin }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - self.origin;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64s(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }

    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
}

/// Reads CDR primitives back; every read is bounds-checked so that a damaged or foreign
/// payload is an error, never a panic.
pub struct Reader<'a> {
    data: &'a [u8],
    /// Offset into `data` (header included).
    pos: usize,
}

impl<'a> Reader<'a> {
    /// Checks the encapsulation header and positions the reader after it.
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < 4 {
            return Err(CdrError::NoHeader { len: data.len() });
        }
        if data[..2] != HEADER_LE[..2] {
            return Err(CdrError::Encapsulation([data[0], data[1]]));
        }
        Ok(Self { data, pos: 4 })
    }

    fn take<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], CdrError> {
        let rel = self.pos - 4;
        let at = self.pos + (N - rel % N) % N;
        let end = at + N;
        let bytes = self.data.get(at..end).ok_or(CdrError::Truncated { what, at, end, len: self.data.len() })?;
        self.pos = end;
        Ok(bytes.try_into().expect("slice has length N"))
    }

    pub fn i32(&mut self) -> Result<i32, CdrError> {
        self.take::<4>("int32").map(i32::from_le_bytes)
    }

    pub fn u32(&mut self) -> Result<u32, CdrError> {
        self.take::<4>("uint32").map(u32::from_le_bytes)
    }

    pub fn u64(&mut self) -> Result<u64, CdrError> {
        self.take::<8>("uint64").map(u64::from_le_bytes)
    }

    pub fn f64(&mut self) -> Result<f64, CdrError> {
        self.take::<8>("float64").map(f64::from_le_bytes)
    }

    pub fn f64s<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    pub fn bool(&mut self) -> Result<bool, CdrError> {
        let at = self.pos;
        let [b] = self.take::<1>("bool")?;
        match b {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(CdrError::BadBool { at, value }),
        }
    }

    /// Ends the message. Up to 3 trailing bytes are accepted because some CDR writers pad a
    /// message to a multiple of 4; more means the payload has a layout other than the one read.
    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    pub fn finish(self) -> Result<(), CdrError> {
        match self.data.len() - self.pos {
            extra @ 4.. => Err(CdrError::TrailingBytes { extra }),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_round_trip_bit_for_bit() {
        let mut buf = Vec::new();
        let mut w = Writer::new(&mut buf);
        w.i32(-7);
        w.u32(u32::MAX);
        w.bool(true);
        w.u64(0x0123_4567_89ab_cdef);
        w.f64s(&[f64::MIN_POSITIVE, -0.0, f64::NAN, 1.0 / 3.0]);
        w.bool(false);
        let mut r = Reader::new(&buf).unwrap();
        assert_eq!(r.i32().unwrap(), -7);
        assert_eq!(r.u32().unwrap(), u32::MAX);
        assert!(r.bool().unwrap());
        assert_eq!(r.u64().unwrap(), 0x0123_4567_89ab_cdef);
        let f = r.f64s::<4>().unwrap();
        let want = [f64::MIN_POSITIVE, -0.0, f64::NAN, 1.0 / 3.0];
        assert_eq!(f.map(f64::to_bits), want.map(f64::to_bits));
        assert!(!r.bool().unwrap());
        r.finish().unwrap();
    }

    #[test]
    fn uint64_after_an_8_byte_time_is_not_padded_and_after_a_bool_is() {
        // builtin_interfaces/Time (int32 + uint32) is 8 bytes, so a uint64 follows directly.
        let mut buf = Vec::new();
        let mut w = Writer::new(&mut buf);
        w.i32(1);
        w.u32(2);
        w.u64(3);
        assert_eq!(buf.len(), 4 + 16);
        assert_eq!(&buf[..4], &HEADER_LE);
        assert_eq!(&buf[4..20], &[1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, 0, 0, 0, 0]);

        // Alignment is relative to the payload, not the buffer: after one bool the next
        // uint64 starts 8 bytes past the header (buffer offset 12), not at buffer offset 8.
        let mut buf = Vec::new();
        let mut w = Writer::new(&mut buf);
        w.bool(true);
        w.u64(9);
        assert_eq!(buf.len(), 4 + 16);
        assert_eq!(&buf[4..12], &[1, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(u64::from_le_bytes(buf[12..20].try_into().unwrap()), 9);
        let mut r = Reader::new(&buf).unwrap();
        assert!(r.bool().unwrap());
        assert_eq!(r.u64().unwrap(), 9);
    }

    #[test]
    fn truncated_or_foreign_payloads_are_errors() {
        let mut buf = Vec::new();
        let mut w = Writer::new(&mut buf);
        w.i32(1);
        w.u32(2);
        w.u64(3);
        w.f64(4.0);
        for cut in 0..buf.len() {
            let short = &buf[..cut];
            let res = Reader::new(short).and_then(|mut r| {
                r.i32()?;
                r.u32()?;
                r.u64()?;
                r.f64()?;
                r.finish()
            });
            assert!(res.is_err(), "a payload cut to {cut} bytes decoded");
        }
        let e = Reader::new(&[0x00, 0x00, 0, 0, 1, 2, 3, 4]).err().unwrap();
        assert_eq!(e, CdrError::Encapsulation([0, 0]));
        let mut r = Reader::new(&[0, 1, 0, 0, 2]).unwrap();
        assert_eq!(r.bool(), Err(CdrError::BadBool { at: 4, value: 2 }));
        let r = Reader::new(&[0, 1, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(r.finish(), Err(CdrError::TrailingBytes { extra: 4 }));
    }
}
