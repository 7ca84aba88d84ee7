//! Target `robocap_toml`: arbitrary text as a lab's `robocap.toml` into the setup parser
//! (`robocap::live::deploy::parse_setup_offline`, the checks `load_setup` runs, with
//! `devices.arm` taken only as an IP address so that no input makes the target resolve a host
//! name).
//!
//! Properties: no panic; a setup that is accepted can be used as `robocap pour` uses it
//! without a panic: the scale reader's configuration and its read stamper, the real-time
//! loop's spin time, and a pour controller built from `[control]` and ticked through a pour's
//! worth of time (10 ms ticks, then a jump of an hour) with no samples.

use robocap::io::scale_reader::ReadStamper;
use robocap::live::deploy::parse_setup_offline;
use robocap::live::session::scale_reader_config;
use robocap_controller::{
    Controller, Decision, Phase, Reading, StopPlan, StopQuery, StopRule, TickInputs, Window,
};
use std::path::Path;
use std::time::Duration;

/// A rule that never decides: the controller's own timeouts and checks end the pour.
struct Never;

impl StopRule for Never {
    fn begin(&mut self, _rest: &Window) {}

    fn read(&mut self, _window: &Window, _phase: Phase, _tilt_deg: f32) -> Reading {
        Reading::default()
    }

    fn decide(&mut self, _query: &StopQuery) -> Decision {
        Decision::Continue
    }
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(setup) = parse_setup_offline(Path::new("/lab/robocap.toml"), text) else {
        return;
    };
    if let Some(cfg) = scale_reader_config(&setup.devices) {
        let mut stamper = ReadStamper::new(cfg.baud);
        stamper.stamp(1_000_000, 64);
    }
    let _ = Duration::from_nanos(setup.realtime.spin_ns);
    let mut controller = Controller::new(
        setup.control.clone(),
        StopPlan::at_target(100.0),
        Box::new(Never),
    )
    .expect("validated [control] builds a controller");
    let mut now_ns = 0u64;
    for tick in 0..64 {
        now_ns += if tick == 63 {
            3_600_000_000_000
        } else {
            10_000_000
        };
        controller.tick(&TickInputs {
            now_ns,
            jaws: [&[], &[]],
            arm: &[],
            interrupt: false,
        });
    }
}
