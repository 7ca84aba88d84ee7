//! Target `xarm_report`: arbitrary bytes as a report-port TCP stream (30003) into the stream
//! splitter (`StreamSplitter::report`), and every report it delivers (and the input itself)
//! into the real-report parser (`RealReportView`, `RealReport::parse`), as the arm thread
//! reads them.
//!
//! Properties: no panic; the reports, errors and counters do not depend on how the stream is
//! cut into reads; each report is exactly as long as its size field; parse/emit round trips:
//! an accepted report emits its 87 bytes (135 with force/torque data) exactly as received,
//! except the size field when the report was longer than what robocap reads.

use super::xarm_command::check_split;
use robocap::proto::xarm::report::{REAL_REPORT_FT_LEN, REAL_REPORT_LEN};
use robocap::proto::xarm::{RealReport, RealReportView, StreamSplitter};

fn report(bytes: &[u8]) {
    let view = RealReportView::new_unchecked(bytes);
    let Ok(r) = RealReport::parse(&view) else {
        return;
    };
    let size = view.size() as usize;
    let mut buf = [0u8; REAL_REPORT_FT_LEN];
    let n = r
        .emit(&mut buf)
        .unwrap_or_else(|e| panic!("{r:?} parsed but does not emit: {e}"));
    let expected = if size >= REAL_REPORT_FT_LEN {
        REAL_REPORT_FT_LEN
    } else {
        REAL_REPORT_LEN
    };
    assert_eq!(n, expected);
    assert_eq!(&buf[4..n], &bytes[4..n], "{r:?}");
    if size == n {
        assert_eq!(&buf[..4], &bytes[..4]);
    }
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    for frame in check_split(StreamSplitter::report, data) {
        let size = u32::from_be_bytes([frame[0], frame[1], frame[2], frame[3]]);
        assert_eq!(frame.len(), size as usize);
        report(&frame);
    }
    report(data);
}
