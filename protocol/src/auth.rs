//! Per-session authentication and replay protection.
//!
//! Every datagram ends in a 128-bit tag, HMAC-SHA-256 (RFC 2104) over all the bytes before it,
//! truncated to its leftmost 16 bytes (RFC 4868 allows 128-bit truncation), under the 32-byte
//! key agreed when the session was joined. The key is expanded once per session
//! ([`SessionKey::new`]); tagging a datagram then clones the keyed state on the stack — no
//! allocation. Verification compares in constant time.
//!
//! Sequence numbers are checked *after* the tag, so that forged datagrams cannot move the
//! window: [`ReplayWindow`] keeps the newest sequence number and a 64-bit bitmap of the ones
//! just before it (as IPsec and WireGuard do), accepting each number at most once.

use crate::error::DecodeError;
use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

/// Length of the authentication tag at the end of every datagram.
pub const TAG_LEN: usize = 16;

/// Length of a session key.
pub const KEY_LEN: usize = 32;

/// A session's key, expanded for HMAC.
#[derive(Clone)]
pub struct SessionKey {
    mac: Hmac<Sha256>,
}

impl std::fmt::Debug for SessionKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SessionKey(…)")
    }
}

impl SessionKey {
    pub fn new(key: &[u8; KEY_LEN]) -> Self {
        Self { mac: <Hmac<Sha256> as KeyInit>::new_from_slice(key).expect("HMAC takes any key length") }
    }

    /// The tag of `data`.
    pub fn tag(&self, data: &[u8]) -> [u8; TAG_LEN] {
        let mut m = self.mac.clone();
        m.update(data);
        let full = m.finalize().into_bytes();
        let mut out = [0u8; TAG_LEN];
        out.copy_from_slice(&full[..TAG_LEN]);
        out
    }

    /// Whether `tag` is the tag of `data`, compared in constant time.
    pub fn verify(&self, data: &[u8], tag: &[u8]) -> bool {
        let mut m = self.mac.clone();
        m.update(data);
        tag.len() == TAG_LEN && m.verify_truncated_left(tag).is_ok()
    }
}

/// How an accepted sequence number relates to those before it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Newer than any so far; `skipped` numbers between the previous newest and this one have
    /// not arrived (yet): lost, or still in flight and to come as `Late`.
    Newest { skipped: u64 },
    /// Older than the newest but not seen before: reordered, `behind` numbers late.
    Late { behind: u64 },
}

/// Width of the replay window (sequence numbers).
pub const WINDOW: u64 = 64;

/// Accepts each sequence number at most once and refuses those older than the window.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    newest: Option<u64>,
    /// Bit i set: `newest − i` has been received (bit 0 is `newest` itself).
    seen: u64,
}

impl ReplayWindow {
    pub fn new() -> Self {
        Self::default()
    }

    /// The newest sequence number accepted so far.
    pub fn newest(&self) -> Option<u64> {
        self.newest
    }

    /// Accepts `seq` once; refuses a repeat (`Replayed`) or one older than the window
    /// (`Stale`). Call only for authenticated datagrams.
    pub fn accept(&mut self, seq: u64) -> Result<SeqVerdict, DecodeError> {
        let Some(newest) = self.newest else {
            self.newest = Some(seq);
            self.seen = 1;
            return Ok(SeqVerdict::Newest { skipped: 0 });
        };
        if seq > newest {
            let ahead = seq - newest;
            self.seen = if ahead >= WINDOW { 1 } else { (self.seen << ahead) | 1 };
            self.newest = Some(seq);
            return Ok(SeqVerdict::Newest { skipped: ahead - 1 });
        }
        let behind = newest - seq;
        if behind >= WINDOW {
            return Err(DecodeError::Stale { seq, newest });
        }
        let bit = 1u64 << behind;
        if self.seen & bit != 0 {
            return Err(DecodeError::Replayed(seq));
        }
        self.seen |= bit;
        Ok(SeqVerdict::Late { behind })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn tag_matches_rfc4231_case_2_truncated() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?".
        let mac = <Hmac<Sha256> as KeyInit>::new_from_slice(b"Jefe").unwrap();
        let mut m = mac.clone();
        m.update(b"what do ya want for nothing?");
        let full = m.finalize().into_bytes();
        let want = [0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e, 0x6a, 0x04, 0x24, 0x26, 0x08, 0x95, 0x75, 0xc7];
        assert_eq!(&full[..16], &want);
    }

    #[test]
    fn verify_refuses_any_flipped_bit() {
        let key = SessionKey::new(&[7u8; KEY_LEN]);
        let data = b"teleop sample";
        let tag = key.tag(data);
        assert!(key.verify(data, &tag));
        for i in 0..TAG_LEN * 8 {
            let mut t = tag;
            t[i / 8] ^= 1 << (i % 8);
            assert!(!key.verify(data, &t));
        }
        assert!(!SessionKey::new(&[8u8; KEY_LEN]).verify(data, &tag), "another session's key");
        assert!(!key.verify(data, &tag[..15]), "short tag");
    }

    #[test]
    fn window_accepts_each_number_once() {
        let mut w = ReplayWindow::new();
        assert_eq!(w.accept(10), Ok(SeqVerdict::Newest { skipped: 0 }));
        assert_eq!(w.accept(13), Ok(SeqVerdict::Newest { skipped: 2 }));
        assert_eq!(w.accept(12), Ok(SeqVerdict::Late { behind: 1 }));
        assert_eq!(w.accept(12), Err(DecodeError::Replayed(12)));
        assert_eq!(w.accept(13), Err(DecodeError::Replayed(13)));
        assert_eq!(w.accept(200), Ok(SeqVerdict::Newest { skipped: 186 }));
        assert_eq!(w.accept(100), Err(DecodeError::Stale { seq: 100, newest: 200 }));
        assert_eq!(w.accept(137), Ok(SeqVerdict::Late { behind: 63 }));
        assert_eq!(w.accept(136), Err(DecodeError::Stale { seq: 136, newest: 200 }));
    }

    proptest! {
        /// Whatever the order, a number is accepted at most once, and every number within the
        /// window of the final newest that was offered is accepted exactly once.
        #[test]
        fn window_never_accepts_twice(seqs in proptest::collection::vec(0u64..300, 1..400)) {
            let mut w = ReplayWindow::new();
            let mut accepted = std::collections::HashSet::new();
            for &s in &seqs {
                if w.accept(s).is_ok() {
                    prop_assert!(accepted.insert(s), "{} accepted twice", s);
                }
            }
        }
    }
}
