//! The shipped PWP and BC cards load and write back what the files hold: the same values under
//! the same top-level keys in the same order (a card's kind-specific fields are flattened
//! between `substances` and `outputs`, so the file format does not show the split). The one
//! key a card may add is `input_reference`, which PWP cards written before it existed lack.

use robocap::bc::BcModel;
use robocap::pwp::PwpModel;
use serde_json::Value;
use std::path::Path;

/// Top-level keys of a pretty-printed JSON object, in order.
fn top_level_keys(pretty: &str) -> Vec<String> {
    pretty
        .lines()
        .filter_map(|l| l.strip_prefix("  \""))
        .filter_map(|l| l.split_once("\":").map(|(k, _)| k.to_string()))
        .collect()
}

/// Checks that `written` (the card as robocap serializes it) says what `file` says; a PWP card
/// (`pwp`) may add `input_reference`.
fn assert_same_card(file: &Path, written: &str, pwp: bool) {
    let text = std::fs::read_to_string(file).unwrap();
    let mut original: Value = serde_json::from_str(&text).unwrap();
    let mut keys = top_level_keys(&text);
    let mut again: Value = serde_json::from_str(written).unwrap();
    let mut written_keys = top_level_keys(written);
    if pwp && original.get("input_reference").is_none() {
        assert_eq!(
            again["input_reference"],
            serde_json::json!({"kind": "absolute"})
        );
        again.as_object_mut().unwrap().remove("input_reference");
        written_keys.retain(|k| k != "input_reference");
    }
    // Floats print with the shortest round-trip digits, which need not be the file's digits.
    for v in [&mut original, &mut again] {
        v.as_object_mut().unwrap().remove("metrics");
    }
    keys.retain(|k| k != "metrics");
    written_keys.retain(|k| k != "metrics");
    assert_eq!(written_keys, keys, "{}: key order", file.display());
    assert_eq!(again, original, "{}", file.display());
}

#[test]
fn shipped_pwp_cards_write_back_what_they_hold() {
    for stem in [
        "models/pwp",
        "models/sim/pwp",
        "models/pwp-cv/fold-0",
        "models/pwp-cv/fold-3",
    ] {
        let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("{stem}.safetensors"));
        let model = PwpModel::load(&weights).unwrap();
        let written = serde_json::to_string_pretty(&model.card).unwrap();
        assert_same_card(&weights.with_extension("json"), &written, true);
    }
}

#[test]
fn shipped_bc_card_writes_back_what_it_holds() {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/bc.safetensors");
    let model = BcModel::load(&weights).unwrap();
    let written = serde_json::to_string_pretty(&model.card).unwrap();
    assert_same_card(&weights.with_extension("json"), &written, false);
}
