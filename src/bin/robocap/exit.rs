//! `robocap`'s exit codes, defined once: what `main` returns, what `--help` and
//! docs/deployment.md list.
//!
//! A command that ends in a way a script must tell apart (a pour aborted, refused, or kept
//! incompletely) returns an [`Exit`] error with its code; any other error is a refusal when it
//! carries one ([`robocap::live::refusal::is_refusal`]) and a set-up error otherwise.

use std::fmt;
use std::process::ExitCode;

/// The pour (every pour, for collect-owe) ended done, and everything was kept.
pub const DONE: u8 = 0;
/// A set-up error: devices, files, configuration, models (nothing was poured, or a
/// collect-owe pour could not run at all). Also the code of every other failing command.
pub const SETUP: u8 = 1;
/// clap's code for a command line it cannot parse (an unknown flag, a missing value). clap
/// exits with it by itself; it is here for the help and the test that checks it.
#[allow(dead_code)]
pub const USAGE: u8 = 2;
/// The pour ran and was aborted safely (a fault or Ctrl-C); the trial is kept.
pub const ABORTED: u8 = 3;
/// The pour would not start: a request robocap refuses (an unknown substance, a target
/// without a stop weight in the calibration, a taken trial id, an unsure classification, the
/// wrist not upright or the devices not ready when the controller checked). Nothing moved.
pub const REFUSED: u8 = 4;
/// The pour ended done, but part of its record could not be kept (`save_problems` in the
/// report says what).
pub const INCOMPLETE: u8 = 5;

/// The list for `--help` (keep in step with docs/deployment.md, "Exit codes").
pub const HELP: &str = "\
Exit codes (robocap pour, robocap collect-owe; other commands use 0 and 1):
  0  done: the pour ended done (collect-owe: every pour done) and everything was kept
  1  set-up error: devices, files, configuration, models (collect-owe: a pour failed to run)
  2  usage: the command line did not parse (clap)
  3  aborted: the pour ran and was aborted safely (collect-owe: some pour not done)
  4  refused: the pour would not start (unknown substance, no stop weight for the target,
     a taken id, an unsure classification, wrist not upright, devices not ready); nothing moved
  5  incomplete: the pour ended done, but part of its record could not be kept";

/// An ending with its own exit code and what to say on stderr.
#[derive(Debug)]
pub struct Exit {
    /// One of the codes above.
    pub code: u8,
    /// One line for stderr.
    pub message: String,
}

impl Exit {
    /// An ending with `code`, saying `message`.
    pub fn new(code: u8, message: impl Into<String>) -> Exit {
        Exit {
            code,
            message: message.into(),
        }
    }
}

impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// The exit code for a command's error.
pub fn code_for(e: &anyhow::Error) -> u8 {
    if let Some(x) = e.chain().find_map(|c| c.downcast_ref::<Exit>()) {
        x.code
    } else if robocap::live::refusal::is_refusal(e) {
        REFUSED
    } else {
        SETUP
    }
}

/// [`code_for`] as a process exit code.
pub fn exit_code(e: &anyhow::Error) -> ExitCode {
    ExitCode::from(code_for(e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use robocap::live::refusal::Refused;

    #[test]
    fn errors_map_to_their_codes() {
        let aborted = anyhow::Error::new(Exit::new(ABORTED, "aborted"));
        assert_eq!(code_for(&aborted), ABORTED);
        let refused = anyhow::Error::new(Refused::Target("no".into())).context("pour");
        assert_eq!(code_for(&refused), REFUSED);
        assert_eq!(code_for(&anyhow::anyhow!("teensy0: gone")), SETUP);
        let codes = [DONE, SETUP, USAGE, ABORTED, REFUSED, INCOMPLETE];
        for (i, c) in codes.iter().enumerate() {
            assert!(!codes[..i].contains(c), "{c} twice");
            assert!(HELP.contains(&format!("  {c}  ")), "{c} not in the help");
        }
    }
}
