//! A CoLa message: command kind, name and parameters of a payload; `sFA` error codes.

use super::fields::{AsciiFields, Fields};
use super::{Error, Framing, SCANDATA};

/// Command type of a message (the first three bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `sRN` read variable (host → device).
    Read,
    /// `sRA` read answer.
    ReadReply,
    /// `sWN` write variable.
    Write,
    /// `sWA` write answer.
    WriteReply,
    /// `sMN` method call.
    Method,
    /// `sAN` method answer.
    MethodReply,
    /// `sEN` event (un)subscription.
    Subscribe,
    /// `sEA` event subscription answer.
    SubscribeReply,
    /// `sSN` event data (e.g. each scan).
    Event,
    /// `sFA` error answer.
    Error,
    /// Any other three bytes.
    Unknown([u8; 3]),
}

impl Kind {
    pub(super) fn from_bytes(b: [u8; 3]) -> Self {
        match &b {
            b"sRN" => Self::Read,
            b"sRA" => Self::ReadReply,
            b"sWN" => Self::Write,
            b"sWA" => Self::WriteReply,
            b"sMN" => Self::Method,
            b"sAN" => Self::MethodReply,
            b"sEN" => Self::Subscribe,
            b"sEA" => Self::SubscribeReply,
            b"sSN" => Self::Event,
            b"sFA" => Self::Error,
            _ => Self::Unknown(b),
        }
    }

    /// True for messages a device sends (answers, events, errors).
    pub fn is_from_device(self) -> bool {
        matches!(
            self,
            Self::ReadReply
                | Self::WriteReply
                | Self::MethodReply
                | Self::SubscribeReply
                | Self::Event
                | Self::Error
        )
    }
}

/// A payload split into command type, name and body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Message<'a> {
    /// Command type.
    pub kind: Kind,
    /// Variable / method / event name (empty for `sFA`).
    pub name: &'a [u8],
    /// Bytes after the name and its separating space (`sFA`: the error code bytes).
    pub body: &'a [u8],
}

impl Message<'_> {
    /// True for an `LMDscandata` scan (`sSN` event or `sRA` answer).
    pub fn is_scandata(&self) -> bool {
        self.name == SCANDATA && matches!(self.kind, Kind::Event | Kind::ReadReply)
    }
}

/// Split a payload: `sXX name[ body]`, or `sFA` followed by the error code.
///
/// # Errors
/// [`Error::BadCommand`] when the payload is shorter than 4 bytes, the type does not start
/// with `s` or no space follows it.
pub fn parse_message(payload: &[u8]) -> Result<Message<'_>, Error> {
    let Some(&[t0, t1, t2]) = payload.get(..3) else {
        return Err(Error::BadCommand);
    };
    let kind = Kind::from_bytes([t0, t1, t2]);
    if t0 != b's' {
        return Err(Error::BadCommand);
    }
    let rest = payload.get(3..).unwrap_or(&[]);
    if kind == Kind::Error {
        return Ok(Message {
            kind,
            name: &[],
            body: rest,
        });
    }
    let rest = rest.strip_prefix(b" ").ok_or(Error::BadCommand)?;
    let (name, body) = match rest.iter().position(|&b| b == b' ') {
        Some(p) => (
            rest.get(..p).unwrap_or(&[]),
            rest.get(p + 1..).unwrap_or(&[]),
        ),
        None => (rest, &[][..]),
    };
    if name.is_empty() {
        return Err(Error::BadCommand);
    }
    Ok(Message { kind, name, body })
}

/// The error code of an `sFA` message (CoLa-B: u16 BE right after `sFA`; CoLa-A: one token).
///
/// # Errors
/// [`Error::BadCommand`] when `m` is not `sFA`, [`Error::Truncated`] / [`Error::BadNumber`]
/// for a missing or malformed code.
pub fn error_code(framing: Framing, m: &Message<'_>) -> Result<u16, Error> {
    if m.kind != Kind::Error {
        return Err(Error::BadCommand);
    }
    match framing {
        Framing::B => {
            let Some(&[hi, lo]) = m.body.get(..2) else {
                return Err(Error::Truncated);
            };
            Ok(u16::from_be_bytes([hi, lo]))
        }
        Framing::A => {
            let mut f = AsciiFields::new(m.body.strip_prefix(b" ").unwrap_or(m.body));
            let v = f.num(2)?;
            Ok(v as u16)
        }
    }
}
