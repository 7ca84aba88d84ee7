//! Target `model_card`: a model card's JSON and a safetensors weight file, joined by a NUL
//! byte, into the loaders of every kind of model robocap runs (`PwpModel::from_bytes`,
//! `BcModel::from_bytes`, `ClassifierModel::from_bytes`: what their `load` runs on the two
//! files it reads).
//!
//! Properties: no panic, no abort on a huge allocation, no hang; a model that is accepted can
//! be used as the program uses it without a panic: a PWP predicts a window and becomes a pour
//! controller (the OWE rule), a BC model becomes a pour controller (the BC rule), a classifier
//! becomes a predictor (whose constructor panics on a card that disagrees with its network)
//! and classifies a closing (an error, such as a non-finite output of finite but huge
//! weights, is fine; a panic is not); and its card, written back as the trainer writes it, is
//! accepted again with the same weights.

use super::parts;
use robocap::bc::BcModel;
use robocap::classify::model::ClassifierModel;
use robocap::classify::predictor::ClassifierPredictor;
use robocap::dataset::ELECTRODES;
use robocap::pwp::{ModelError, PwpModel, PwpPredictor};
use robocap::stop::{bc_controller, owe_controller};
use robocap_controller::{ControlConfig, StopPlan};
use std::path::Path;

/// Most samples of a closing the target feeds a classifier (a card may ask for more).
const MAX_CLOSING: usize = 4_096;

/// The model `load` reads from `card` and `weights`, if it accepts them; then its card, written
/// back as the trainer writes it (`card_of`), must be accepted again with the same weights.
fn accepted<M, C: serde::Serialize>(
    card: &str,
    load: impl Fn(&str) -> Result<M, ModelError>,
    card_of: impl Fn(&M) -> &C,
) -> Option<M> {
    let model = load(card).ok()?;
    let json = serde_json::to_string_pretty(card_of(&model)).expect("a card serializes");
    if let Err(e) = load(&json) {
        panic!("the card written back is refused: {e}\n{json}");
    }
    Some(model)
}

fn pwp(path: &Path, card: &str, weights: &[u8]) {
    let load = |c: &str| PwpModel::from_bytes(path, c, weights);
    let Some(model) = accepted(card, load, |m| &m.card) else {
        return;
    };
    let Some(row) = model
        .card
        .substances
        .first()
        .and_then(|s| model.card.substance_row(s))
    else {
        return;
    };
    let mut predictor = PwpPredictor::new(model.clone(), 1);
    predictor.set_rest_level(&[500.0; ELECTRODES]);
    let window = vec![600.0; predictor.window_len()];
    predictor.predict(&window, row);
    let plan = StopPlan::at_target(100.0);
    let _ = owe_controller(
        ControlConfig::default(),
        plan,
        PwpPredictor::new(model, 1),
        row,
    );
}

fn bc(path: &Path, card: &str, weights: &[u8]) {
    let load = |c: &str| BcModel::from_bytes(path, c, weights);
    let Some(model) = accepted(card, load, |m| &m.card) else {
        return;
    };
    if let Some(substance) = model.card.substances.first() {
        let _ = bc_controller(&model, substance, 100.0, ControlConfig::default());
    }
}

fn classifier(path: &Path, card: &str, weights: &[u8]) {
    let load = |c: &str| ClassifierModel::from_bytes(path, c, weights);
    let Some(model) = accepted(card, load, |m| &m.card) else {
        return;
    };
    let mut predictor = ClassifierPredictor::new(model);
    if predictor.samples() <= MAX_CLOSING {
        let closing = vec![[500.0; ELECTRODES]; predictor.samples()];
        // Finite weights may still overflow to a non-finite output: a clean error, no panic.
        let _ = predictor.classify(&closing);
    }
}

/// Checks the properties on `data` (see the module documentation).
pub fn check(data: &[u8]) {
    let [card, weights] = parts::<2>(data);
    let (Some(card), Some(weights)) = (card, weights) else {
        return;
    };
    let Ok(card) = std::str::from_utf8(card) else {
        return;
    };
    let path = Path::new("models/fuzz.safetensors");
    pwp(path, card, weights);
    bc(path, card, weights);
    classifier(path, card, weights);
}
