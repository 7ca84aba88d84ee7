//! Offline training (the `robocap-train` binary's library side).

pub mod owe;
pub mod pwp;
