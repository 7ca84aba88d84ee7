//! Wire formats of the rig's devices: one definition of each, used by both sides (the virtual
//! devices of the rig emit what the real devices send; the controller's reader threads decode
//! it).
//!
//! * [`teensy`]: the Teensy LC capacitance frames (binary and text) and a resynchronising
//!   streaming decoder.
//! * [`scale`]: the HX711 sketch's `grams:` lines and lab balance print formats.
//! * [`xarm`]: the xArm private TCP protocol, the gripper's Modbus RTU tunnel and the real-time
//!   report stream.
//!
//! Each format follows the smoltcp pattern: a zero-copy view over bytes with its field offsets
//! in one private module and a `check_len` after which no accessor panics, plus a typed value
//! with `parse`, `emit` and `buffer_len`. Errors are small `Copy` enums naming what is wrong.
//! Streaming decoders own fixed buffers and never allocate after construction, so they can run
//! on reader threads feeding the real-time loop.

mod line;
pub mod scale;
pub mod teensy;
pub mod xarm;
