//! Why a datagram was refused. Every variant names what was wrong, so that a drop can be
//! counted by reason and a client told what to fix.

/// A refused datagram.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("datagram of {got} bytes, expected {want}")]
    BadLength { got: usize, want: usize },
    #[error("not a teleop datagram (bad magic)")]
    BadMagic,
    #[error("protocol version {0} is not supported (this side speaks {ver})", ver = crate::PROTOCOL_VERSION)]
    UnsupportedVersion(u16),
    #[error("unknown message kind {0}")]
    UnknownKind(u8),
    #[error("message kind {got} where {want} was expected")]
    WrongKind { got: u8, want: u8 },
    #[error("unknown flag bits {0:#04x} set")]
    UnknownFlags(u8),
    #[error("reserved bytes are not zero")]
    ReservedNotZero,
    #[error("task dimension {0} outside 1..=6")]
    BadDimension(u8),
    /// A well-formed sample whose dimension is not its session's (a planar master's sample to a
    /// 3-D session, or the other way round).
    #[error("a sample of dimension {got} for a session of dimension {session}")]
    WrongDimension { got: u8, session: u8 },
    #[error("{field} component {index} is not finite")]
    NonFinite { field: &'static str, index: usize },
    #[error("{field} component {index} is out of range (|v| ≤ {limit})")]
    OutOfRange { field: &'static str, index: usize, limit: f64 },
    #[error("{field} component {index} beyond the task dimension is not zero")]
    UnusedNotZero { field: &'static str, index: usize },
    #[error("authentication tag does not match (forged, corrupted or wrong session key)")]
    BadTag,
    #[error("sequence number {0} was already received (replay or duplicate)")]
    Replayed(u64),
    #[error("sequence number {seq} is older than the replay window (newest {newest})")]
    Stale { seq: u64, newest: u64 },
}

impl DecodeError {
    /// A short stable name per variant, for drop counters and logs.
    pub fn reason(&self) -> &'static str {
        match self {
            DecodeError::BadLength { .. } => "bad_length",
            DecodeError::BadMagic => "bad_magic",
            DecodeError::UnsupportedVersion(_) => "unsupported_version",
            DecodeError::UnknownKind(_) => "unknown_kind",
            DecodeError::WrongKind { .. } => "wrong_kind",
            DecodeError::UnknownFlags(_) => "unknown_flags",
            DecodeError::ReservedNotZero => "reserved_not_zero",
            DecodeError::BadDimension(_) => "bad_dimension",
            DecodeError::WrongDimension { .. } => "wrong_dimension",
            DecodeError::NonFinite { .. } => "non_finite",
            DecodeError::OutOfRange { .. } => "out_of_range",
            DecodeError::UnusedNotZero { .. } => "unused_not_zero",
            DecodeError::BadTag => "bad_tag",
            DecodeError::Replayed(_) => "replayed",
            DecodeError::Stale { .. } => "stale",
        }
    }
}
