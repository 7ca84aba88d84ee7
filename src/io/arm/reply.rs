//! A reply of the command port, checked and copied out of the client's buffers
//! ([`OwnedReply`]), and how strictly its status byte is read ([`Expect`]).

use std::fmt;
use std::net::SocketAddr;

use crate::proto::xarm::cmd::{CmdError, Reply, Status};
use crate::proto::xarm::frame::{Frame, Header};

use super::error::ArmError;

/// Largest reply frame an [`OwnedReply`] holds (a 255-byte version text or a 125-register
/// Modbus read fit).
pub const MAX_REPLY_LEN: usize = 272;

/// A reply frame copied out of the client's buffers, with the times of its round trip.
///
/// Invariant: the bytes are a frame that [`Reply::parse`] accepted.
#[derive(Clone, Copy)]
pub struct OwnedReply {
    bytes: [u8; MAX_REPLY_LEN],
    /// Bytes used in `bytes`; `7..=MAX_REPLY_LEN`.
    len: usize,
    /// When the request had been written, [`robocap_rt::now_ns`].
    pub written_ns: u64,
    /// When the reply had been read.
    pub received_ns: u64,
}

impl fmt::Debug for OwnedReply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OwnedReply")
            .field("reply", &self.reply())
            .field("written_ns", &self.written_ns)
            .field("received_ns", &self.received_ns)
            .finish()
    }
}

impl OwnedReply {
    /// The frame's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// Transaction and protocol ids.
    pub fn header(&self) -> Header {
        Frame::new_unchecked(self.bytes()).header()
    }

    /// The register.
    pub fn register(&self) -> u8 {
        Frame::new_unchecked(self.bytes()).register()
    }

    /// The status byte.
    pub fn status(&self) -> Status {
        Status(Frame::new_unchecked(self.bytes()).status())
    }

    /// The parsed reply.
    pub fn reply(&self) -> Reply<'_> {
        match Reply::parse(&Frame::new_unchecked(self.bytes())) {
            Ok(r) => r,
            // The bytes were parsed by `XarmClient::call` before they were stored.
            Err(e) => unreachable!("an OwnedReply holds only parsed replies: {e}"),
        }
    }
}

/// How strictly a helper reads a reply's status byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// Only 0x08 (invalid) fails: queries, stops, the tool bus.
    Query,
    /// 0x08 and 0x40 (error pending) fail: enabling, modes.
    Setup,
    /// 0x08, 0x40 and 0x10 (not ready) fail: anything that should make the arm move.
    Motion,
}

impl Expect {
    fn failing_bits(self) -> u8 {
        match self {
            Expect::Query => Status::INVALID,
            Expect::Setup => Status::INVALID | Status::ERROR,
            Expect::Motion => Status::INVALID | Status::ERROR | Status::NOT_READY,
        }
    }

    /// Whether a status passes.
    pub fn accepts(self, status: Status) -> bool {
        status.0 & self.failing_bits() == 0
    }
}

/// Checks a reply frame with the request's transaction id and copies it out.
pub(super) fn owned(
    addr: SocketAddr,
    register: u8,
    sent: Header,
    bytes: &[u8],
    written_ns: u64,
    received_ns: u64,
) -> Result<OwnedReply, ArmError> {
    let frame = Frame::new_unchecked(bytes);
    let got = frame.header();
    if got.protocol != sent.protocol || frame.register() != register {
        return Err(ArmError::WrongEcho {
            addr,
            register,
            sent,
            got,
            got_register: frame.register(),
        });
    }
    if bytes.len() > MAX_REPLY_LEN {
        return Err(ArmError::BadFrame {
            addr,
            register,
            error: CmdError::BufferTooSmall {
                need: bytes.len(),
                have: MAX_REPLY_LEN,
            },
        });
    }
    Reply::parse(&frame).map_err(|error| ArmError::BadFrame {
        addr,
        register,
        error,
    })?;
    let mut out = OwnedReply {
        bytes: [0; MAX_REPLY_LEN],
        len: bytes.len(),
        written_ns,
        received_ns,
    };
    out.bytes[..bytes.len()].copy_from_slice(bytes);
    Ok(out)
}
