//! Target `owe_calibration`: arbitrary text as a calibration file
//! (`calibration/**/owe-<substance>.toml`) into `robocap::stop::owe::OweCalibration::parse`
//! (what `OweCalibration::load` runs on the file's text).
//!
//! Properties: no panic; an accepted calibration can be used as a pour uses it: plans for
//! targets across the range a pour may ask for, and the overpour and stop weight at flows
//! across its range; and it round-trips: written back (`to_toml`, what `save` writes) it reads
//! back as a calibration that writes the same text again.

use robocap::stop::owe::OweCalibration;
use std::path::Path;

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("calibration/owe-fuzz.toml");
    let Ok(cal) = OweCalibration::parse(path, text) else {
        return;
    };
    for target_g in [0.0, 0.5, 10.0, 50.0, 150.0, 1_000.0, 1e6] {
        let _ = cal.plan(target_g);
        for flow_g_s in [0.0, 1.0, cal.plan_flow_g_s(), 100.0] {
            let _ = cal.overpour_at_g(target_g, flow_g_s);
            let _ = cal.stop_weight_at(target_g, flow_g_s);
        }
    }
    let written = cal.to_toml().expect("an accepted calibration serializes");
    let back = OweCalibration::parse(path, &written)
        .unwrap_or_else(|e| panic!("the written calibration is refused: {e}\n{written}"));
    assert_eq!(
        back.to_toml().unwrap(),
        written,
        "written twice, different texts"
    );
}
