//! Modbus RTU for the gripper on the xArm's tool RS485 bus, and the Modbus CRC16.
//!
//! The gripper (slave id 8, 2 Mbaud, functions 0x03 and 0x10, big-endian registers) hangs on
//! the tool RS485 bus. A client reaches it by tunnelling RTU frames through register 124 on
//! port 502 ([`super::cmd::Request::Rs485Rtu`]): the parameters are the host id (9, the robot's
//! tool bus) followed by the RTU frame *without* its CRC (the controller adds and checks it on
//! the bus), and the reply carries the host id and the device's response, again without CRC.
//! Sources: the SDK's `gripper_modbus_w16s` / `gripper_modbus_r16s` / `tgpio_set_modbus`
//! (`xarm/core/wrapper/uxbus_cmd.py`) and the xArm Gripper user manual (section 3.4.3, Modbus
//! TCP examples through register 0x7C; section 3.5, Modbus RTU examples with CRC).
//!
//! On the bus itself (an emulated gripper behind a simulated tool board, or a USB-RS485
//! adapter) each frame ends in the Modbus CRC16 ([`crc16`], low byte first):
//! [`RtuRequest::emit_adu`] / [`RtuRequest::parse_adu`] add and check it.

/// Slave id of the xArm Gripper (`XCONF.GRIPPER_ID`).
pub const GRIPPER_ID: u8 = 8;
/// Host id of the robot's tool RS485 bus (`XCONF.ROBOT_RS485_HOST_ID`).
pub const ROBOT_RS485_HOST_ID: u8 = 9;
/// Host id of the control box RS485 bus (`XCONF.CONTROL_BOX_RS485_HOST_ID`).
pub const CONTROL_BOX_RS485_HOST_ID: u8 = 11;
/// Baud rates by index, as in tool register `0x0A0B` (`UxbusCmd.BAUDRATES`).
pub const BAUDRATES: [u32; 13] = [
    4_800, 9_600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 921_600, 1_000_000, 1_500_000,
    2_000_000, 2_500_000,
];
/// The baud index the SDK expects before gripper calls: 11, 2 Mbaud.
pub const GRIPPER_BAUD_INDEX: i32 = 11;

/// Tool-board registers read and written through registers 128 and 127 (`XCONF.ServoConf`).
pub mod tool_reg {
    /// RS485 baud index, read address (`MODBUS_BAUDRATE & 0x0FFF`).
    pub const MODBUS_BAUDRATE: u16 = 0x0A0B;
    /// RS485 baud index, write address.
    pub const MODBUS_BAUDRATE_WRITE: u16 = 0x1A0B;
    /// Soft reboot of the tool board (written with 1 after a baud change).
    pub const SOFT_REBOOT: u16 = 0x0607;
    /// Tool digital inputs.
    pub const DIGITAL_IN: u16 = 0x0A14;
    /// Tool digital outputs.
    pub const DIGITAL_OUT: u16 = 0x0A15;
    /// Tool analog input 0.
    pub const ANALOG_IN0: u16 = 0x0A16;
    /// Tool analog input 1.
    pub const ANALOG_IN1: u16 = 0x0A17;
}

/// xArm Gripper registers (`XCONF.ServoConf`, gripper manual section 3.5).
pub mod gripper_reg {
    /// Status: 0 stopped, 1 moving, 0x10 gripping (read).
    pub const STATUS: u16 = 0x0000;
    /// Error code (read; 0 = none).
    pub const ERR_CODE: u16 = 0x000F;
    /// Enable (1) / disable (0).
    pub const CON_EN: u16 = 0x0100;
    /// Mode (0 = position).
    pub const CON_MODE: u16 = 0x0101;
    /// Write 1 to clear the error.
    pub const RESET_ERR: u16 = 0x0109;
    /// Position speed, r/min.
    pub const POS_SPD: u16 = 0x0303;
    /// Target position, 2 registers, big-endian `i32` pulses.
    pub const TARGET_POS: u16 = 0x0700;
    /// Current position, 2 registers, big-endian `i32` pulses.
    pub const CURR_POS: u16 = 0x0702;
    /// Software version (3 registers from here: major, minor, revision).
    pub const SOFT_VER: u16 = 0x0801;
}

/// Read holding registers.
pub const FN_READ_HOLDING: u8 = 0x03;
/// Write multiple registers.
pub const FN_WRITE_MULTIPLE: u8 = 0x10;
/// Most registers one request may read or write (Modbus limit for 0x10).
pub const MAX_REGISTERS: u16 = 123;
/// Most data bytes of a read-holding-registers response: 125 registers, the Modbus limit for
/// 0x03. The parser refuses more, as the emitter does (a response it reads, it can write).
pub const MAX_READ_BYTES: usize = 2 * 125;

/// Modbus CRC16: reflected polynomial 0xA001, initial value 0xFFFF. On the wire the low byte
/// comes first (`crc16(..).to_le_bytes()`).
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xA001
            } else {
                crc >> 1
            };
        }
    }
    crc
}

/// Split an RTU frame into its body and check its CRC; returns the body.
pub fn check_crc(adu: &[u8]) -> Result<&[u8], RtuError> {
    if adu.len() < 4 {
        return Err(RtuError::Truncated { len: adu.len() });
    }
    let (body, crc) = adu.split_at(adu.len() - 2);
    let found = u16::from_le_bytes([crc[0], crc[1]]);
    let computed = crc16(body);
    if found != computed {
        return Err(RtuError::Crc { computed, found });
    }
    Ok(body)
}

/// What is wrong with an RTU frame, or why one cannot be emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtuError {
    /// Too short for its function.
    Truncated {
        /// Bytes present.
        len: usize,
    },
    /// A function code other than 0x03, 0x10 (or an exception response).
    UnknownFunction(u8),
    /// The byte count, register count and data length disagree, or a frame has trailing bytes.
    Inconsistent,
    /// More than [`MAX_REGISTERS`] registers, or zero.
    RegisterCount(u16),
    /// The CRC does not match.
    Crc {
        /// CRC of the body.
        computed: u16,
        /// CRC in the frame.
        found: u16,
    },
    /// The output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
}

impl core::fmt::Display for RtuError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RtuError::Truncated { len } => write!(f, "RTU frame truncated at {len} bytes"),
            RtuError::UnknownFunction(fc) => write!(f, "RTU function 0x{fc:02X} not supported"),
            RtuError::Inconsistent => write!(f, "RTU byte and register counts disagree"),
            RtuError::RegisterCount(n) => write!(f, "RTU register count {n} out of 1..=123"),
            RtuError::Crc { computed, found } => {
                write!(f, "RTU CRC 0x{found:04X}, computed 0x{computed:04X}")
            }
            RtuError::BufferTooSmall { need, have } => {
                write!(f, "buffer of {have} bytes, {need} needed")
            }
        }
    }
}

impl std::error::Error for RtuError {}

fn room(buf: &[u8], need: usize) -> Result<(), RtuError> {
    if buf.len() < need {
        Err(RtuError::BufferTooSmall {
            need,
            have: buf.len(),
        })
    } else {
        Ok(())
    }
}

fn count_ok(n: u16) -> Result<(), RtuError> {
    if (1..=MAX_REGISTERS).contains(&n) {
        Ok(())
    } else {
        Err(RtuError::RegisterCount(n))
    }
}

/// Register `i` of big-endian register data.
pub fn register_u16(values: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_be_bytes([
        *values.get(2 * i)?,
        *values.get(2 * i + 1)?,
    ]))
}

/// The first two registers as one big-endian `i32` (gripper positions; SDK `to_s32`).
pub fn registers_i32(values: &[u8]) -> Option<i32> {
    let b = values.get(..4)?;
    Some(i32::from_be_bytes([b[0], b[1], b[2], b[3]]))
}

/// An RTU request (what the client sends to the gripper).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtuRequest<'a> {
    /// Function 0x03.
    ReadHolding {
        /// Slave id.
        slave: u8,
        /// First register.
        addr: u16,
        /// Registers to read.
        count: u16,
    },
    /// Function 0x10.
    WriteMultiple {
        /// Slave id.
        slave: u8,
        /// First register.
        addr: u16,
        /// Register values, big-endian, two bytes each.
        values: &'a [u8],
    },
}

impl<'a> RtuRequest<'a> {
    /// Bytes [`RtuRequest::emit`] writes (no CRC).
    pub fn buffer_len(&self) -> usize {
        match self {
            RtuRequest::ReadHolding { .. } => 6,
            RtuRequest::WriteMultiple { values, .. } => 7 + values.len(),
        }
    }

    /// Parse a request without CRC (as tunnelled through register 124).
    pub fn parse(pdu: &'a [u8]) -> Result<RtuRequest<'a>, RtuError> {
        if pdu.len() < 6 {
            return Err(RtuError::Truncated { len: pdu.len() });
        }
        let (slave, function) = (pdu[0], pdu[1]);
        let addr = u16::from_be_bytes([pdu[2], pdu[3]]);
        let count = u16::from_be_bytes([pdu[4], pdu[5]]);
        match function {
            FN_READ_HOLDING => {
                if pdu.len() != 6 {
                    return Err(RtuError::Inconsistent);
                }
                count_ok(count)?;
                Ok(RtuRequest::ReadHolding { slave, addr, count })
            }
            FN_WRITE_MULTIPLE => {
                if pdu.len() < 7 {
                    return Err(RtuError::Truncated { len: pdu.len() });
                }
                count_ok(count)?;
                let bytes = usize::from(pdu[6]);
                if bytes != 2 * usize::from(count) || pdu.len() != 7 + bytes {
                    return Err(RtuError::Inconsistent);
                }
                Ok(RtuRequest::WriteMultiple {
                    slave,
                    addr,
                    values: &pdu[7..],
                })
            }
            f => Err(RtuError::UnknownFunction(f)),
        }
    }

    /// Write the request without CRC; returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, RtuError> {
        let need = self.buffer_len();
        room(buf, need)?;
        match *self {
            RtuRequest::ReadHolding { slave, addr, count } => {
                count_ok(count)?;
                buf[0] = slave;
                buf[1] = FN_READ_HOLDING;
                buf[2..4].copy_from_slice(&addr.to_be_bytes());
                buf[4..6].copy_from_slice(&count.to_be_bytes());
            }
            RtuRequest::WriteMultiple {
                slave,
                addr,
                values,
            } => {
                if values.len() % 2 != 0 {
                    return Err(RtuError::Inconsistent);
                }
                let count = u16::try_from(values.len() / 2).unwrap_or(u16::MAX);
                count_ok(count)?;
                buf[0] = slave;
                buf[1] = FN_WRITE_MULTIPLE;
                buf[2..4].copy_from_slice(&addr.to_be_bytes());
                buf[4..6].copy_from_slice(&count.to_be_bytes());
                buf[6] = values.len() as u8;
                buf[7..need].copy_from_slice(values);
            }
        }
        Ok(need)
    }

    /// Parse a bus frame: check and strip the CRC, then [`RtuRequest::parse`].
    pub fn parse_adu(adu: &'a [u8]) -> Result<RtuRequest<'a>, RtuError> {
        RtuRequest::parse(check_crc(adu)?)
    }

    /// Write a bus frame: the request and its CRC; returns its length.
    pub fn emit_adu(&self, buf: &mut [u8]) -> Result<usize, RtuError> {
        room(buf, self.buffer_len() + 2)?;
        let n = self.emit(buf)?;
        let crc = crc16(&buf[..n]).to_le_bytes();
        buf[n..n + 2].copy_from_slice(&crc);
        Ok(n + 2)
    }
}

/// An RTU response (what the gripper answers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtuResponse<'a> {
    /// Function 0x03: the registers read.
    ReadHolding {
        /// Slave id.
        slave: u8,
        /// Register values, big-endian, two bytes each.
        values: &'a [u8],
    },
    /// Function 0x10: the registers written.
    WriteMultiple {
        /// Slave id.
        slave: u8,
        /// First register.
        addr: u16,
        /// Registers written.
        count: u16,
    },
    /// An exception (function code with bit 7 set).
    Exception {
        /// Slave id.
        slave: u8,
        /// The request's function code (bit 7 clear).
        function: u8,
        /// Modbus exception code.
        code: u8,
    },
}

impl<'a> RtuResponse<'a> {
    /// Bytes [`RtuResponse::emit`] writes (no CRC).
    pub fn buffer_len(&self) -> usize {
        match self {
            RtuResponse::ReadHolding { values, .. } => 3 + values.len(),
            RtuResponse::WriteMultiple { .. } => 6,
            RtuResponse::Exception { .. } => 3,
        }
    }

    /// Parse a response without CRC (as tunnelled through register 124).
    pub fn parse(pdu: &'a [u8]) -> Result<RtuResponse<'a>, RtuError> {
        if pdu.len() < 3 {
            return Err(RtuError::Truncated { len: pdu.len() });
        }
        let (slave, function) = (pdu[0], pdu[1]);
        match function {
            FN_READ_HOLDING => {
                let bytes = usize::from(pdu[2]);
                if bytes == 0 || bytes % 2 != 0 || bytes > MAX_READ_BYTES || pdu.len() != 3 + bytes
                {
                    return Err(RtuError::Inconsistent);
                }
                Ok(RtuResponse::ReadHolding {
                    slave,
                    values: &pdu[3..],
                })
            }
            FN_WRITE_MULTIPLE => {
                if pdu.len() != 6 {
                    return Err(if pdu.len() < 6 {
                        RtuError::Truncated { len: pdu.len() }
                    } else {
                        RtuError::Inconsistent
                    });
                }
                Ok(RtuResponse::WriteMultiple {
                    slave,
                    addr: u16::from_be_bytes([pdu[2], pdu[3]]),
                    count: u16::from_be_bytes([pdu[4], pdu[5]]),
                })
            }
            f if f & 0x80 != 0 => {
                if pdu.len() != 3 {
                    return Err(RtuError::Inconsistent);
                }
                Ok(RtuResponse::Exception {
                    slave,
                    function: f & 0x7F,
                    code: pdu[2],
                })
            }
            f => Err(RtuError::UnknownFunction(f)),
        }
    }

    /// Write the response without CRC; returns its length.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, RtuError> {
        let need = self.buffer_len();
        room(buf, need)?;
        match *self {
            RtuResponse::ReadHolding { slave, values } => {
                if values.is_empty() || values.len() % 2 != 0 || values.len() > MAX_READ_BYTES {
                    return Err(RtuError::Inconsistent);
                }
                buf[0] = slave;
                buf[1] = FN_READ_HOLDING;
                buf[2] = values.len() as u8;
                buf[3..need].copy_from_slice(values);
            }
            RtuResponse::WriteMultiple { slave, addr, count } => {
                buf[0] = slave;
                buf[1] = FN_WRITE_MULTIPLE;
                buf[2..4].copy_from_slice(&addr.to_be_bytes());
                buf[4..6].copy_from_slice(&count.to_be_bytes());
            }
            RtuResponse::Exception {
                slave,
                function,
                code,
            } => {
                buf[0] = slave;
                buf[1] = function | 0x80;
                buf[2] = code;
            }
        }
        Ok(need)
    }

    /// Parse a bus frame: check and strip the CRC, then [`RtuResponse::parse`].
    pub fn parse_adu(adu: &'a [u8]) -> Result<RtuResponse<'a>, RtuError> {
        RtuResponse::parse(check_crc(adu)?)
    }

    /// Write a bus frame: the response and its CRC; returns its length.
    pub fn emit_adu(&self, buf: &mut [u8]) -> Result<usize, RtuError> {
        room(buf, self.buffer_len() + 2)?;
        let n = self.emit(buf)?;
        let crc = crc16(&buf[..n]).to_le_bytes();
        buf[n..n + 2].copy_from_slice(&crc);
        Ok(n + 2)
    }
}
