//! Target `modbus`: arbitrary bytes into the gripper's Modbus RTU parsers
//! (`robocap::proto::xarm::modbus`: `RtuRequest` / `RtuResponse`, with and without CRC), as
//! the client reads the gripper's responses and the simulated gripper reads requests.
//!
//! Properties: no panic; parse/emit round trips: every request or response a parser accepts
//! emits back to exactly the bytes it was parsed from (PDU, or ADU with its CRC).

use robocap::proto::xarm::modbus::{RtuRequest, RtuResponse};

/// Emits with `emit` into a fresh buffer; panics naming `what` if the emitter refuses.
fn emitted(
    what: &dyn std::fmt::Debug,
    emit: impl FnOnce(&mut [u8]) -> Result<usize, robocap::proto::xarm::RtuError>,
) -> Vec<u8> {
    let mut buf = [0u8; 512];
    let n = emit(&mut buf).unwrap_or_else(|e| panic!("{what:?} parsed but does not emit: {e}"));
    buf[..n].to_vec()
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    if let Ok(r) = RtuRequest::parse(data) {
        assert_eq!(r.buffer_len(), data.len());
        assert_eq!(emitted(&r, |b| r.emit(b)), data, "{r:?}");
    }
    if let Ok(r) = RtuRequest::parse_adu(data) {
        assert_eq!(emitted(&r, |b| r.emit_adu(b)), data, "{r:?}");
    }
    if let Ok(r) = RtuResponse::parse(data) {
        assert_eq!(r.buffer_len(), data.len());
        assert_eq!(emitted(&r, |b| r.emit(b)), data, "{r:?}");
    }
    if let Ok(r) = RtuResponse::parse_adu(data) {
        assert_eq!(emitted(&r, |b| r.emit_adu(b)), data, "{r:?}");
    }
}
