//! The xArm gripper (Modbus RTU slave 8 on the tool's RS485 bus), driven through the command
//! port: register 124 tunnels the Modbus frames, register 128 reads the tool board. As the SDK
//! does, the client first checks that tool register `0x0A0B` says 2 Mbaud; robocap never
//! reconfigures the tool board itself.
//!
//! These are methods of [`XarmClient`] (one connection carries arm and gripper requests
//! alike); this file holds only what is the gripper's.

use crate::proto::xarm::cmd::{reg, ReplyBody, Request};
use crate::proto::xarm::modbus::{
    gripper_reg, registers_i32, tool_reg, RtuRequest, RtuResponse, GRIPPER_BAUD_INDEX, GRIPPER_ID,
    ROBOT_RS485_HOST_ID,
};

use super::client::XarmClient;
use super::error::ArmError;
use super::reply::{Expect, OwnedReply};

/// Gripper position pulses per millimetre of opening (850 pulses = 85 mm, fully open).
pub const GRIPPER_PULSES_PER_MM: f32 = 10.0;
/// Widest opening the gripper reaches, mm.
pub const GRIPPER_MAX_OPENING_MM: f32 = 85.0;

impl XarmClient {
    /// Register 128: a tool-board register, e.g. [`tool_reg::MODBUS_BAUDRATE`].
    pub fn tool_read16(&mut self, addr: u16) -> Result<i32, ArmError> {
        let reply = self.call_checked(
            Request::ToolRead16 {
                host_id: ROBOT_RS485_HOST_ID,
                addr,
            },
            Expect::Query,
        )?;
        match reply.reply().body {
            ReplyBody::ToolRead16(v) => Ok(v),
            _ => Err(self.unexpected(reg::TGPIO_R16B, "not a tool register value")),
        }
    }

    /// Checks, as the SDK does before gripper calls, that tool register `0x0A0B` says baud
    /// index 11 (2 Mbaud); robocap does not reconfigure the tool board.
    pub fn gripper_check_baud(&mut self) -> Result<(), ArmError> {
        let found = self.tool_read16(tool_reg::MODBUS_BAUDRATE)?;
        if found == GRIPPER_BAUD_INDEX {
            Ok(())
        } else {
            Err(ArmError::ToolBaud {
                addr: self.addr(),
                found,
            })
        }
    }

    /// Writes gripper registers from `gripper_register` on (Modbus 0x10 through register
    /// 124), without judging the answer; see [`XarmClient::check_gripper_write`].
    pub fn send_gripper_write(
        &mut self,
        gripper_register: u16,
        values: &[u16],
    ) -> Result<OwnedReply, ArmError> {
        let mut data = [0u8; 8];
        if values.is_empty() || values.len() > data.len() / 2 {
            return Err(ArmError::Refused {
                addr: self.addr(),
                register: reg::RS485_RTU,
                why: "robocap writes 1 to 4 gripper registers at a time",
            });
        }
        for (chunk, v) in data.chunks_exact_mut(2).zip(values) {
            chunk.copy_from_slice(&v.to_be_bytes());
        }
        let rtu = RtuRequest::WriteMultiple {
            slave: GRIPPER_ID,
            addr: gripper_register,
            values: &data[..2 * values.len()],
        };
        self.send_rtu(rtu)
    }

    fn send_rtu(&mut self, rtu: RtuRequest<'_>) -> Result<OwnedReply, ArmError> {
        let mut pdu = [0u8; 32];
        let n = rtu.emit(&mut pdu).map_err(|_| ArmError::Refused {
            addr: self.addr(),
            register: reg::RS485_RTU,
            why: "the Modbus request does not encode",
        })?;
        self.call(Request::Rs485Rtu {
            host_id: ROBOT_RS485_HOST_ID,
            pdu: &pdu[..n],
        })
    }

    /// Judges the answer to a gripper write: status 0x08 (nothing answered on the bus), a
    /// Modbus exception, or a response that does not echo the write are errors.
    pub fn check_gripper_write(
        &self,
        reply: &OwnedReply,
        gripper_register: u16,
        count: u16,
    ) -> Result<(), ArmError> {
        self.check(reply, Expect::Query)?;
        match self.rtu_response(reply)? {
            RtuResponse::WriteMultiple { addr, count: c, .. }
                if addr == gripper_register && c == count =>
            {
                Ok(())
            }
            other => Err(self.modbus_error(gripper_register, &other)),
        }
    }

    /// The error for a Modbus response that is not the one asked for: an exception, or a
    /// response to something else.
    fn modbus_error(&self, gripper_register: u16, response: &RtuResponse<'_>) -> ArmError {
        let exception = match response {
            RtuResponse::Exception { code, .. } => Some(*code),
            _ => None,
        };
        ArmError::Modbus {
            addr: self.addr(),
            gripper_register,
            exception,
        }
    }

    fn rtu_response<'r>(&self, reply: &'r OwnedReply) -> Result<RtuResponse<'r>, ArmError> {
        let ReplyBody::Rs485Rtu { pdu, .. } = reply.reply().body else {
            return Err(self.unexpected(reg::RS485_RTU, "not an RTU response"));
        };
        RtuResponse::parse(pdu)
            .map_err(|_| self.unexpected(reg::RS485_RTU, "malformed Modbus RTU response"))
    }

    /// Writes gripper registers and checks the answer.
    pub fn gripper_write(&mut self, gripper_register: u16, values: &[u16]) -> Result<(), ArmError> {
        let reply = self.send_gripper_write(gripper_register, values)?;
        self.check_gripper_write(&reply, gripper_register, values.len() as u16)
    }

    /// Reads `K` gripper registers from `gripper_register` on (Modbus 0x03).
    pub fn gripper_read<const K: usize>(
        &mut self,
        gripper_register: u16,
    ) -> Result<[u16; K], ArmError> {
        let reply = self.send_rtu(RtuRequest::ReadHolding {
            slave: GRIPPER_ID,
            addr: gripper_register,
            count: K as u16,
        })?;
        self.check(&reply, Expect::Query)?;
        match self.rtu_response(&reply)? {
            RtuResponse::ReadHolding { values, .. } if values.len() == 2 * K => {
                Ok(core::array::from_fn(|i| {
                    u16::from_be_bytes([values[2 * i], values[2 * i + 1]])
                }))
            }
            other => Err(self.modbus_error(gripper_register, &other)),
        }
    }

    /// Enables (or disables) the gripper (register `0x0100`).
    pub fn gripper_enable(&mut self, on: bool) -> Result<(), ArmError> {
        self.gripper_write(gripper_reg::CON_EN, &[u16::from(on)])
    }

    /// Puts the gripper in position mode (register `0x0101` = 0).
    pub fn gripper_position_mode(&mut self) -> Result<(), ArmError> {
        self.gripper_write(gripper_reg::CON_MODE, &[0])
    }

    /// The baud check, enable and position mode: what the gripper needs before targets.
    pub fn prepare_gripper(&mut self) -> Result<(), ArmError> {
        self.gripper_check_baud()?;
        self.gripper_enable(true)?;
        self.gripper_position_mode()
    }

    /// The target-position registers (`0x0700`, two, big-endian `i32` pulses) for an opening
    /// in mm, or why it is refused.
    pub fn gripper_target_registers(opening_mm: f32) -> Result<[u16; 2], &'static str> {
        if !(opening_mm.is_finite() && (0.0..=GRIPPER_MAX_OPENING_MM).contains(&opening_mm)) {
            return Err("gripper opening must lie in 0..=85 mm");
        }
        let pulses = (opening_mm * GRIPPER_PULSES_PER_MM).round() as i32 as u32;
        Ok([(pulses >> 16) as u16, pulses as u16])
    }

    /// Sends a gripper target opening in mm, without judging the answer (the arm thread
    /// passes the status on); see [`XarmClient::check_gripper_write`].
    pub fn send_gripper_opening_mm(&mut self, opening_mm: f32) -> Result<OwnedReply, ArmError> {
        let regs = Self::gripper_target_registers(opening_mm).map_err(|why| ArmError::Refused {
            addr: self.addr(),
            register: reg::RS485_RTU,
            why,
        })?;
        self.send_gripper_write(gripper_reg::TARGET_POS, &regs)
    }

    /// Moves the gripper to an opening in mm (after [`XarmClient::prepare_gripper`]).
    pub fn gripper_set_opening_mm(&mut self, opening_mm: f32) -> Result<(), ArmError> {
        let reply = self.send_gripper_opening_mm(opening_mm)?;
        self.check_gripper_write(&reply, gripper_reg::TARGET_POS, 2)
    }

    /// The gripper's opening now, mm (register `0x0702`).
    pub fn gripper_opening_mm(&mut self) -> Result<f32, ArmError> {
        let regs: [u16; 2] = self.gripper_read(gripper_reg::CURR_POS)?;
        let mut b = [0u8; 4];
        b[..2].copy_from_slice(&regs[0].to_be_bytes());
        b[2..].copy_from_slice(&regs[1].to_be_bytes());
        let pulses = registers_i32(&b).unwrap_or(0);
        Ok(pulses as f32 / GRIPPER_PULSES_PER_MM)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gripper_targets_are_pulses() {
        assert_eq!(XarmClient::gripper_target_registers(85.0), Ok([0, 850]));
        assert_eq!(XarmClient::gripper_target_registers(30.04), Ok([0, 300]));
        assert!(XarmClient::gripper_target_registers(86.0).is_err());
        assert!(XarmClient::gripper_target_registers(-1.0).is_err());
    }
}
