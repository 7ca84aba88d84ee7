//! The "real" report stream (port 30003), pushed by the controller every few milliseconds.
//!
//! Layout as the official SDK reads it (`__handle_report_real` in `xarm/x3/base.py`, and
//! `_Report30003DataStructure` in `xarm/x3/report.py`; `TCP_REPORT_REAL_BUF_SIZE = 87`):
//!
//! | bytes    | field                                                                    |
//! |----------|--------------------------------------------------------------------------|
//! | 0..4     | `u32` BE size of the whole report, these 4 bytes included (87 or 135)    |
//! | 4        | state in the low nibble, mode in the high nibble                         |
//! | 5..7     | `u16` BE number of buffered commands                                     |
//! | 7..35    | 7 x `fp32` LE actual joint angles, radians                               |
//! | 35..59   | 6 x `fp32` LE actual TCP pose: x, y, z mm, roll, pitch, yaw rad           |
//! | 59..87   | 7 x `fp32` LE estimated joint torques                                    |
//! | 87..111  | 6 x `fp32` LE external force/torque (only when size >= 135)             |
//! | 111..135 | 6 x `fp32` LE raw force/torque sensor values (only when size >= 135)    |
//!
//! The SDK frames the stream by the size field (`recv_report_proc`; see
//! [`super::frame::StreamSplitter::report`]) and treats state 4 or 5 as "not ready".

use super::cmd::JOINTS;

/// Size of a real report without force/torque sensor data.
pub const REAL_REPORT_LEN: usize = 87;
/// Size of a real report with force/torque sensor data.
pub const REAL_REPORT_FT_LEN: usize = 135;

/// Field offsets of the real report.
mod field {
    use core::ops::Range;
    pub const SIZE: Range<usize> = 0..4;
    pub const STATE_MODE: usize = 4;
    pub const CMD_NUM: Range<usize> = 5..7;
    pub const ANGLES: usize = 7;
    pub const POSE: usize = 35;
    pub const TORQUE: usize = 59;
    pub const FT_EXT: usize = 87;
    pub const FT_RAW: usize = 111;
}

/// What is wrong with bytes offered as a report, or why one cannot be emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportError {
    /// The buffer is shorter than 87 bytes or than its size field.
    Truncated {
        /// Bytes present.
        have: usize,
        /// Bytes needed.
        need: usize,
    },
    /// The size field is below 87 (not a real report).
    SizeField(u32),
    /// State or mode does not fit its nibble (emit).
    Nibble,
    /// The output buffer is too small (emit).
    BufferTooSmall {
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
}

impl core::fmt::Display for ReportError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ReportError::Truncated { have, need } => {
                write!(f, "report truncated: {have} of {need} bytes")
            }
            ReportError::SizeField(s) => write!(f, "report size field {s} is below 87"),
            ReportError::Nibble => write!(f, "state and mode must each be below 16"),
            ReportError::BufferTooSmall { need, have } => {
                write!(f, "buffer of {have} bytes, {need} needed")
            }
        }
    }
}

impl std::error::Error for ReportError {}

/// A zero-copy view of a real report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealReportView<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> RealReportView<T> {
    /// Wrap a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> RealReportView<T> {
        RealReportView { buffer }
    }

    /// Wrap a buffer that passes [`RealReportView::check_len`].
    pub fn new_checked(buffer: T) -> Result<RealReportView<T>, ReportError> {
        let v = RealReportView::new_unchecked(buffer);
        v.check_len()?;
        Ok(v)
    }

    /// Check that the buffer holds at least 87 bytes, that the size field is at least 87, and
    /// that the buffer holds the whole report; then no accessor panics.
    pub fn check_len(&self) -> Result<(), ReportError> {
        let have = self.buffer.as_ref().len();
        if have < REAL_REPORT_LEN {
            return Err(ReportError::Truncated {
                have,
                need: REAL_REPORT_LEN,
            });
        }
        let size = self.size();
        if (size as usize) < REAL_REPORT_LEN {
            return Err(ReportError::SizeField(size));
        }
        if have < size as usize {
            return Err(ReportError::Truncated {
                have,
                need: size as usize,
            });
        }
        Ok(())
    }

    /// Give the buffer back.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn f32_at(&self, at: usize) -> f32 {
        let b = &self.buffer.as_ref()[at..at + 4];
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }

    fn f32s<const K: usize>(&self, at: usize) -> [f32; K] {
        core::array::from_fn(|i| self.f32_at(at + 4 * i))
    }

    /// The size field.
    pub fn size(&self) -> u32 {
        let b = &self.buffer.as_ref()[field::SIZE];
        u32::from_be_bytes([b[0], b[1], b[2], b[3]])
    }

    /// Motion state (low nibble of byte 4).
    pub fn state(&self) -> u8 {
        self.buffer.as_ref()[field::STATE_MODE] & 0x0F
    }

    /// Motion mode (high nibble of byte 4).
    pub fn mode(&self) -> u8 {
        self.buffer.as_ref()[field::STATE_MODE] >> 4
    }

    /// Buffered commands.
    pub fn cmd_num(&self) -> u16 {
        let b = &self.buffer.as_ref()[field::CMD_NUM];
        u16::from_be_bytes([b[0], b[1]])
    }

    /// Joint angles, radians.
    pub fn joint_angles(&self) -> [f32; JOINTS] {
        self.f32s(field::ANGLES)
    }

    /// TCP pose: x, y, z (mm), roll, pitch, yaw (rad).
    pub fn tcp_pose(&self) -> [f32; 6] {
        self.f32s(field::POSE)
    }

    /// Estimated joint torques.
    pub fn joint_torques(&self) -> [f32; JOINTS] {
        self.f32s(field::TORQUE)
    }

    /// Force/torque sensor data (external, raw) when the report carries it.
    pub fn force_torque(&self) -> Option<ForceTorque> {
        (self.size() as usize >= REAL_REPORT_FT_LEN).then(|| ForceTorque {
            external: self.f32s(field::FT_EXT),
            raw: self.f32s(field::FT_RAW),
        })
    }
}

/// Force/torque sensor data of a 135-byte report.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceTorque {
    /// External force/torque.
    pub external: [f32; 6],
    /// Raw sensor values.
    pub raw: [f32; 6],
}

/// A real report as values.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RealReport {
    /// Motion state (0..=15; 1 moving, 2 sleeping, 3 paused, 4 stopped, 5 reset).
    pub state: u8,
    /// Motion mode (0..=15; 4 = joint velocity).
    pub mode: u8,
    /// Buffered commands.
    pub cmd_num: u16,
    /// Joint angles, radians.
    pub joint_angles: [f32; JOINTS],
    /// TCP pose: x, y, z (mm), roll, pitch, yaw (rad).
    pub tcp_pose: [f32; 6],
    /// Estimated joint torques.
    pub joint_torques: [f32; JOINTS],
    /// Force/torque data; `Some` makes a 135-byte report.
    pub force_torque: Option<ForceTorque>,
}

impl RealReport {
    /// Read a report from a view (checks it first).
    pub fn parse<T: AsRef<[u8]>>(view: &RealReportView<T>) -> Result<RealReport, ReportError> {
        view.check_len()?;
        Ok(RealReport {
            state: view.state(),
            mode: view.mode(),
            cmd_num: view.cmd_num(),
            joint_angles: view.joint_angles(),
            tcp_pose: view.tcp_pose(),
            joint_torques: view.joint_torques(),
            force_torque: view.force_torque(),
        })
    }

    /// Bytes [`RealReport::emit`] writes: 87, or 135 with force/torque data.
    pub fn buffer_len(&self) -> usize {
        if self.force_torque.is_some() {
            REAL_REPORT_FT_LEN
        } else {
            REAL_REPORT_LEN
        }
    }

    /// Write the whole report, size field included; returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, ReportError> {
        if self.state > 0x0F || self.mode > 0x0F {
            return Err(ReportError::Nibble);
        }
        let need = self.buffer_len();
        if buf.len() < need {
            return Err(ReportError::BufferTooSmall {
                need,
                have: buf.len(),
            });
        }
        let buf = &mut buf[..need];
        buf[field::SIZE].copy_from_slice(&(need as u32).to_be_bytes());
        buf[field::STATE_MODE] = self.state | (self.mode << 4);
        buf[field::CMD_NUM].copy_from_slice(&self.cmd_num.to_be_bytes());
        let mut put = |at: usize, v: &[f32]| {
            for (i, x) in v.iter().enumerate() {
                buf[at + 4 * i..at + 4 * i + 4].copy_from_slice(&x.to_le_bytes());
            }
        };
        put(field::ANGLES, &self.joint_angles);
        put(field::POSE, &self.tcp_pose);
        put(field::TORQUE, &self.joint_torques);
        if let Some(ft) = &self.force_torque {
            put(field::FT_EXT, &ft.external);
            put(field::FT_RAW, &ft.raw);
        }
        Ok(need)
    }
}
