//! The shipped PWP with f16 (and bf16) weights against its f32 weights on the 40 real pours:
//! the sliding estimate the controller acts on (`predict_trial` at 10 ms, as `robocap
//! eval-pwp` and `robocap predict` compute it) must stay within a stated bound of the f32
//! estimate everywhere, and every stop level a pour's estimate crosses must be crossed at the
//! same 10 ms row or the next one with the same estimate within the bound.
//!
//! Stop levels: every 5 g from 5 to 145 g (the real pours' targets are 50-125 g; the stop
//! weight lies some grams below the target). Skipped, with the reason printed, when the
//! shared data set is not beside the project.

use std::path::PathBuf;

use robocap::dataset::Dataset;
use robocap::nn::WeightsDtype;
use robocap::predict::{batch_predictor, predict_trial};
use robocap::pwp::PwpModel;

/// Largest |f16 estimate - f32 estimate| accepted anywhere in a pour, g (measured: 0.009 g
/// with the model of sha256 5abc9463..., 2026-12-20; the scale reads to 0.1 g). The margin
/// leaves room for a retrained model.
const F16_BOUND_G: f64 = 0.05;
/// The same for bf16 (7-bit mantissa, 8x f16's rounding; measured 0.09 g).
const BF16_BOUND_G: f64 = 0.5;

fn project() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Row of the first estimate at or above `level`.
fn crossing(w: &[f64], level: f64) -> Option<usize> {
    w.iter().position(|v| *v >= level)
}

#[test]
fn half_weights_keep_the_estimate_and_its_stop_crossings_on_the_real_pours() {
    // CI sets ROBOCAP_REAL_DATA (and fails without the data); elsewhere the shared folder.
    let data_dir = std::env::var_os("ROBOCAP_REAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| project().join("../shared/data/robocap-pours-2023"));
    if !data_dir.join("dataset.json").exists() {
        println!("skipped: {} not found", data_dir.display());
        return;
    }
    let model_path = project().join("models/pwp.safetensors");
    let model = PwpModel::load(&model_path).unwrap();
    let data = Dataset::load(&data_dir).unwrap();
    let mut f32p = batch_predictor(model.clone());
    // The f32 estimate of every pour, once.
    let reference: Vec<Vec<f64>> = data
        .trials
        .iter()
        .map(|trial| {
            predict_trial(&mut f32p, trial, 1)
                .unwrap()
                .iter()
                .map(|r| r.w_hat_g)
                .collect()
        })
        .collect();
    for (dtype, bound) in [
        (WeightsDtype::F16, F16_BOUND_G),
        (WeightsDtype::Bf16, BF16_BOUND_G),
    ] {
        let mut halfp = batch_predictor(model.converted(dtype));
        let (mut max_diff, mut max_at_cross, mut crossings, mut shifted) = (0.0f64, 0.0f64, 0, 0);
        let mut worst_trial = String::new();
        for (trial, a) in data.trials.iter().zip(&reference) {
            let b: Vec<f64> = predict_trial(&mut halfp, trial, 1)
                .unwrap()
                .iter()
                .map(|r| r.w_hat_g)
                .collect();
            assert_eq!(a.len(), b.len());
            let d = a
                .iter()
                .zip(&b)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            if d > max_diff {
                max_diff = d;
                worst_trial = trial.id.clone();
            }
            for level in (1..=29).map(|k| 5.0 * k as f64) {
                let (Some(ka), kb) = (crossing(a, level), crossing(&b, level)) else {
                    continue;
                };
                crossings += 1;
                let kb = kb.unwrap_or_else(|| {
                    panic!("{}: {dtype:?} never reaches {level} g, f32 does", trial.id)
                });
                assert!(
                    ka.abs_diff(kb) <= 1,
                    "{}: {level} g crossed at row {ka} (f32) and {kb} ({dtype:?})",
                    trial.id
                );
                shifted += usize::from(ka != kb);
                max_at_cross = max_at_cross.max((a[ka] - b[ka]).abs());
            }
        }
        println!(
            "{dtype:?} vs f32 on {} real pours: max |estimate diff| {max_diff:.4} g ({worst_trial}); \
             {crossings} stop-level crossings, {shifted} moved by one 10 ms row, max |diff| at a \
             crossing {max_at_cross:.4} g (bound {bound} g)",
            data.trials.len()
        );
        assert!(crossings > 0, "no pour crossed any level");
        assert!(max_diff <= bound, "{dtype:?}: {max_diff} g > {bound} g");
    }
}
