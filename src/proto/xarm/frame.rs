//! The frame of the xArm private TCP protocol (port 502) and stream splitters for TCP.
//!
//! # Frame layout
//!
//! | bytes    | request                    | reply                           |
//! |----------|----------------------------|---------------------------------|
//! | 0..2     | transaction id, `u16` BE   | the request's transaction id    |
//! | 2..4     | protocol id, `u16` BE      | the request's protocol id       |
//! | 4..6     | length `n`, `u16` BE       | length `n`                      |
//! | 6        | register                   | register                        |
//! | 7        | parameters (`n - 1` bytes) | status byte                     |
//! | 8..      |                            | parameters (`n - 2` bytes)      |
//!
//! `length` counts the bytes after the header: register plus parameters (plus the status byte
//! in a reply). 32-bit parameters (`fp32`, `int32`) are little-endian; `u16` parameters (GPIO,
//! addresses) are big-endian. Sources: UFACTORY's protocol manual (`xArm-Developer/ufactory_docs`,
//! `private_tcp_protocol/p05communication-format.md`) and the official Python SDK
//! (`xarm/core/wrapper/uxbus_cmd_tcp.py`: `send_modbus_request` writes `length = pdu_len + 1`,
//! `recv_modbus_response` reads `length - 2` parameter bytes from offset 8).
//!
//! # Protocol ids
//!
//! The SDK sends protocol id 2 ([`PROTOCOL_PRIVATE`]) and, once its report thread runs and the
//! firmware is at least 1.8.6, switches to 3 ([`PROTOCOL_PRIVATE_V3`], `_report_thread_handle`
//! in `xarm/x3/base.py`). It rejects a reply whose protocol id differs from its request's
//! (`check_protocol_header`, `ERR_PROT`), so a server must echo the request's id. Its optional
//! heartbeat thread writes [`HEARTBEAT`] (`00 00 00 01 00 02 00 00`, protocol id 1) every second.
//!
//! # Splitting a TCP stream
//!
//! TCP delivers bytes, not frames: [`StreamSplitter`] reassembles frames from reads of any size
//! in a fixed buffer (no allocation after construction). [`Framing::Command`] uses the header's
//! `length` (the SDK's `recv_proc`: `length = u16(buf[4:6]) + 6`); [`Framing::Report`] uses the
//! `u32` big-endian size that starts every report and counts itself (`recv_report_proc`).

use core::ops::Range;

/// Bytes before the register: transaction id, protocol id, length.
pub const HEADER_LEN: usize = 6;
/// Protocol id of the private protocol.
pub const PROTOCOL_PRIVATE: u16 = 2;
/// Protocol id the SDK switches to after its report thread starts (firmware >= 1.8.6).
pub const PROTOCOL_PRIVATE_V3: u16 = 3;
/// The SDK's heartbeat frame (`HeartBeatThread` in `xarm/core/comm/socket_port.py`).
pub const HEARTBEAT: [u8; 8] = [0, 0, 0, 1, 0, 2, 0, 0];

/// Field offsets of the frame.
mod field {
    use core::ops::Range;
    pub const TRANS_ID: Range<usize> = 0..2;
    pub const PROTOCOL: Range<usize> = 2..4;
    pub const LENGTH: Range<usize> = 4..6;
    pub const REGISTER: usize = 6;
    /// First parameter byte of a request.
    pub const REQUEST_PARAMS: usize = 7;
    /// Status byte of a reply.
    pub const STATUS: usize = 7;
    /// First parameter byte of a reply.
    pub const REPLY_PARAMS: usize = 8;
}

/// What is wrong with bytes offered as a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// The buffer ends before the header, or before the bytes the length field announces.
    Truncated {
        /// Bytes present.
        have: usize,
        /// Bytes needed.
        need: usize,
    },
    /// The length field is too small for a register (0), or for register and status (reply).
    LengthTooSmall {
        /// The length field.
        length: u16,
    },
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::Truncated { have, need } => {
                write!(f, "xArm frame truncated: {have} of {need} bytes")
            }
            FrameError::LengthTooSmall { length } => {
                write!(f, "xArm frame length field {length} is too small")
            }
        }
    }
}

impl std::error::Error for FrameError {}

/// Transaction and protocol ids of a frame: what a reply must echo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Header {
    /// Transaction id (the SDK counts 1..=65535, then 1 again).
    pub trans_id: u16,
    /// Protocol id (2, or 3 after the SDK's switch).
    pub protocol: u16,
}

impl Header {
    /// A header with protocol id 2.
    pub const fn private(trans_id: u16) -> Header {
        Header {
            trans_id,
            protocol: PROTOCOL_PRIVATE,
        }
    }
}

/// A zero-copy view of one frame over any byte buffer.
///
/// [`Frame::check_len`] checks a request's minimum, [`Frame::check_reply_len`] a reply's; after
/// either passes, no accessor it covers panics. Bytes beyond `6 + length` are ignored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wrap a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Frame<T> {
        Frame { buffer }
    }

    /// Wrap a buffer that holds a whole frame with at least a register ([`Frame::check_len`]).
    pub fn new_checked(buffer: T) -> Result<Frame<T>, FrameError> {
        let f = Frame::new_unchecked(buffer);
        f.check_len()?;
        Ok(f)
    }

    /// Check the header, a length of at least 1 (the register) and that the buffer holds
    /// `6 + length` bytes.
    pub fn check_len(&self) -> Result<(), FrameError> {
        self.check_min_length(1)
    }

    /// [`Frame::check_len`] plus a length of at least 2 (register and status byte).
    pub fn check_reply_len(&self) -> Result<(), FrameError> {
        self.check_min_length(2)
    }

    fn check_min_length(&self, min: u16) -> Result<(), FrameError> {
        let have = self.buffer.as_ref().len();
        if have < HEADER_LEN {
            return Err(FrameError::Truncated {
                have,
                need: HEADER_LEN,
            });
        }
        let length = self.length();
        if length < min {
            return Err(FrameError::LengthTooSmall { length });
        }
        let need = HEADER_LEN + usize::from(length);
        if have < need {
            return Err(FrameError::Truncated { have, need });
        }
        Ok(())
    }

    /// Give the buffer back.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn u16_at(&self, r: Range<usize>) -> u16 {
        let b = &self.buffer.as_ref()[r];
        u16::from_be_bytes([b[0], b[1]])
    }

    /// Transaction id.
    pub fn trans_id(&self) -> u16 {
        self.u16_at(field::TRANS_ID)
    }

    /// Protocol id.
    pub fn protocol(&self) -> u16 {
        self.u16_at(field::PROTOCOL)
    }

    /// Transaction and protocol ids.
    pub fn header(&self) -> Header {
        Header {
            trans_id: self.trans_id(),
            protocol: self.protocol(),
        }
    }

    /// The length field.
    pub fn length(&self) -> u16 {
        self.u16_at(field::LENGTH)
    }

    /// Bytes of the whole frame, `6 + length`.
    pub fn total_len(&self) -> usize {
        HEADER_LEN + usize::from(self.length())
    }

    /// The register (function code).
    pub fn register(&self) -> u8 {
        self.buffer.as_ref()[field::REGISTER]
    }

    /// A request's parameters (after the register).
    pub fn request_params(&self) -> &[u8] {
        &self.buffer.as_ref()[field::REQUEST_PARAMS..self.total_len()]
    }

    /// A reply's status byte (needs [`Frame::check_reply_len`]).
    pub fn status(&self) -> u8 {
        self.buffer.as_ref()[field::STATUS]
    }

    /// A reply's parameters (after the status byte; needs [`Frame::check_reply_len`]).
    pub fn reply_params(&self) -> &[u8] {
        &self.buffer.as_ref()[field::REPLY_PARAMS..self.total_len()]
    }

    /// Whether this is the SDK's heartbeat frame.
    pub fn is_heartbeat(&self) -> bool {
        self.buffer.as_ref().get(..HEARTBEAT.len()) == Some(&HEARTBEAT[..])
    }
}

impl<'a> Frame<&'a [u8]> {
    /// A request's parameters, borrowed for the buffer's lifetime.
    pub fn request_params_ref(&self) -> &'a [u8] {
        &self.buffer[field::REQUEST_PARAMS..self.total_len()]
    }

    /// A reply's parameters, borrowed for the buffer's lifetime.
    pub fn reply_params_ref(&self) -> &'a [u8] {
        &self.buffer[field::REPLY_PARAMS..self.total_len()]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Frame<T> {
    fn set_u16(&mut self, r: Range<usize>, v: u16) {
        self.buffer.as_mut()[r].copy_from_slice(&v.to_be_bytes());
    }

    /// Write the transaction id.
    pub fn set_trans_id(&mut self, v: u16) {
        self.set_u16(field::TRANS_ID, v);
    }

    /// Write the protocol id.
    pub fn set_protocol(&mut self, v: u16) {
        self.set_u16(field::PROTOCOL, v);
    }

    /// Write transaction and protocol ids.
    pub fn set_header(&mut self, h: Header) {
        self.set_trans_id(h.trans_id);
        self.set_protocol(h.protocol);
    }

    /// Write the length field.
    pub fn set_length(&mut self, v: u16) {
        self.set_u16(field::LENGTH, v);
    }

    /// Write the register.
    pub fn set_register(&mut self, v: u8) {
        self.buffer.as_mut()[field::REGISTER] = v;
    }

    /// Write a reply's status byte.
    pub fn set_status(&mut self, v: u8) {
        self.buffer.as_mut()[field::STATUS] = v;
    }

    /// A request's parameters, writable (the length field must already be set).
    pub fn request_params_mut(&mut self) -> &mut [u8] {
        let end = self.total_len();
        &mut self.buffer.as_mut()[field::REQUEST_PARAMS..end]
    }

    /// A reply's parameters, writable (the length field must already be set).
    pub fn reply_params_mut(&mut self) -> &mut [u8] {
        let end = self.total_len();
        &mut self.buffer.as_mut()[field::REPLY_PARAMS..end]
    }
}

/// How a byte stream is cut into frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// Port 502: 6-byte header, `u16` BE length at 4..6 counting what follows.
    Command,
    /// Report ports (30001-30003): `u32` BE size at 0..4 counting the whole report.
    Report,
}

impl Framing {
    /// Bytes needed to know a frame's size.
    const fn prefix_len(self) -> usize {
        match self {
            Framing::Command => HEADER_LEN,
            Framing::Report => 4,
        }
    }

    /// The whole frame's size, from its prefix.
    fn total_len(self, prefix: &[u8]) -> usize {
        match self {
            Framing::Command => {
                HEADER_LEN + usize::from(u16::from_be_bytes([prefix[4], prefix[5]]))
            }
            Framing::Report => {
                u32::from_be_bytes([prefix[0], prefix[1], prefix[2], prefix[3]]) as usize
            }
        }
    }

    /// Smallest acceptable whole-frame size.
    const fn min_total(self) -> usize {
        match self {
            // Header and register.
            Framing::Command => HEADER_LEN + 1,
            // Size and at least the state byte.
            Framing::Report => 5,
        }
    }
}

/// What a [`StreamSplitter`] could not deliver as a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitError {
    /// The size prefix announces fewer bytes than a frame has; the prefix was skipped.
    TooShort {
        /// Announced whole-frame size.
        size: usize,
    },
    /// The frame does not fit the splitter's buffer; its bytes are skipped.
    TooLong {
        /// Announced whole-frame size.
        size: usize,
    },
}

impl core::fmt::Display for SplitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SplitError::TooShort { size } => write!(f, "frame size {size} is too short"),
            SplitError::TooLong { size } => write!(f, "frame size {size} exceeds the buffer"),
        }
    }
}

impl std::error::Error for SplitError {}

/// Counters of a [`StreamSplitter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SplitStats {
    /// Frames delivered.
    pub frames: u64,
    /// Errors delivered.
    pub errors: u64,
    /// Bytes skipped (bad prefixes, over-long frames).
    pub bytes_skipped: u64,
}

/// Reassembles length-prefixed frames from a TCP byte stream in a fixed `N`-byte buffer.
///
/// The SDK's control buffer is 1024 bytes (`TCP_CONTROL_BUF_SIZE`); every frame robocap uses is
/// far smaller. A TCP stream cannot be resynchronised by content, so the splitter trusts the
/// size prefixes: an over-long frame is skipped by its announced size, a too-short prefix is
/// skipped by itself, and both are reported.
#[derive(Debug, Clone)]
pub struct StreamSplitter<const N: usize = 1024> {
    framing: Framing,
    buf: [u8; N],
    /// Valid bytes in `buf`; `0..=N`.
    len: usize,
    /// Bytes still to skip of an over-long frame.
    skip: usize,
    stats: SplitStats,
}

impl<const N: usize> StreamSplitter<N> {
    /// A splitter for the given framing.
    ///
    /// # Panics
    /// If `N` is smaller than the framing's size prefix (6 bytes).
    pub fn new(framing: Framing) -> StreamSplitter<N> {
        assert!(N >= HEADER_LEN, "splitter buffer of {N} bytes is below 6");
        StreamSplitter {
            framing,
            buf: [0; N],
            len: 0,
            skip: 0,
            stats: SplitStats::default(),
        }
    }

    /// A splitter for port 502.
    pub fn command() -> StreamSplitter<N> {
        StreamSplitter::new(Framing::Command)
    }

    /// A splitter for a report port.
    pub fn report() -> StreamSplitter<N> {
        StreamSplitter::new(Framing::Report)
    }

    /// Counters so far.
    pub fn stats(&self) -> SplitStats {
        self.stats
    }

    /// Bytes of an unfinished frame held.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Forget buffered bytes (after a reconnect).
    pub fn reset(&mut self) {
        self.len = 0;
        self.skip = 0;
    }

    /// Feed bytes read from the socket; `on_frame` gets every whole frame (exactly its bytes)
    /// or an error, in stream order.
    pub fn feed(&mut self, mut input: &[u8], mut on_frame: impl FnMut(Result<&[u8], SplitError>)) {
        while !input.is_empty() {
            if self.skip > 0 {
                let n = self.skip.min(input.len());
                self.skip -= n;
                self.stats.bytes_skipped += n as u64;
                input = &input[n..];
                continue;
            }
            let prefix = self.framing.prefix_len();
            let want = if self.len < prefix {
                prefix
            } else {
                self.framing.total_len(&self.buf[..prefix])
            };
            let n = (want - self.len).min(input.len());
            self.buf[self.len..self.len + n].copy_from_slice(&input[..n]);
            self.len += n;
            input = &input[n..];
            if self.len < want {
                continue;
            }
            if self.len == prefix {
                let size = self.framing.total_len(&self.buf[..prefix]);
                if size < self.framing.min_total() {
                    self.stats.errors += 1;
                    self.stats.bytes_skipped += prefix as u64;
                    self.len = 0;
                    on_frame(Err(SplitError::TooShort { size }));
                    continue;
                }
                if size > N {
                    self.stats.errors += 1;
                    self.stats.bytes_skipped += prefix as u64;
                    self.skip = size - prefix;
                    self.len = 0;
                    on_frame(Err(SplitError::TooLong { size }));
                    continue;
                }
                if size > prefix {
                    continue;
                }
            }
            self.stats.frames += 1;
            let len = self.len;
            self.len = 0;
            on_frame(Ok(&self.buf[..len]));
        }
    }
}
