//! Offline training (the `robocap-train` binary's library side).

pub mod bc;
pub mod owe;
pub mod pwp;
