//! Target `rig_config`: arbitrary text as a virtual rig's config (`docs/rigs/*.toml`) into
//! `robocap::rig::RigConfig::from_toml`.
//!
//! Properties: no panic; a config that is accepted can be built into what the rig builds from
//! it without a panic in any thread: the simulated world it starts with
//! (`robocap::rig::initial_world`, stepped a few times) and the simulated arm's reply delays
//! (`ArmFaults::reply_schedule`, whose durations once panicked the arm's thread); and it
//! round-trips: written back as TOML it reads as the same config.

use robocap::rig::{initial_world, RigConfig};

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = RigConfig::from_toml(text) else {
        return;
    };
    let _ = cfg.faults.arm.reply_schedule();
    if let Ok(mut world) = initial_world(&cfg.world) {
        for _ in 0..10 {
            world.step(1e-3);
        }
    }
    let written = toml::to_string(&cfg).expect("an accepted config serializes");
    let back = RigConfig::from_toml(&written)
        .unwrap_or_else(|e| panic!("the written config is refused: {e}\n{written}"));
    assert_eq!(back, cfg, "{written}");
}
