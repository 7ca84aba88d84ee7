//! Batch-1 inference latency of the two networks, beside the weight-streaming floor.
//!
//! - `pwp_forward_batch1`: `PwpPredictor::predict` on one window (paper architecture, 5
//!   substances): normalization, the residual MLP, the unit conversion.
//! - `pwp_context_forward_batch1`: the same network reading what the shipped real-data PWP
//!   reads beyond its window (the wrist angle and 16 blocks of 0.2 s of history, 161 more
//!   inputs), with the history's block means rebuilt from a ring of past samples each call,
//!   as the control loop's rule does every frame: the context's cost in the tick.
//! - `pwp_f16_forward_batch1`: `pwp_forward_batch1` with the weights converted to f16
//!   (`PwpModel::converted`), run by the hand-written 16-bit kernel instead of faer.
//! - `classifier_forward_batch1`: the material classifier's shape (2000 inputs, 4 blocks of 256,
//!   81 classes), `ResidualMlp::forward` at batch 1.
//! - `weights_stream_baseline`: one read of every f32 of the PWP's parameter buffer (~2 MB),
//!   summed with independent accumulators so that it runs at memory speed rather than at the
//!   latency of one floating-point add. A batch-1 forward is a chain of matrix-vector products
//!   that reads each weight once, so this is its floor; report the forward as a multiple of it.
//!
//! `cargo bench --bench forward` (short measurement times: about half a minute in all).

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use robocap::nn::{MlpSpec, MlpWorkspace, ResidualMlp, WeightsDtype};
use robocap::pwp::{
    paper_architecture, HistorySpec, InputContext, InputReference, Normalization, PastSamples,
    PwpCard, PwpModel, PwpPredictor, ScalarNorm, TrainingInfo, WindowContext,
};
use robocap::rng::Rng;

const SUBSTANCES: usize = 5;
const ELECTRODES: usize = 10;

fn pwp_model() -> PwpModel {
    pwp_model_reading(InputContext::default())
}

/// The paper's PWP, rest-referenced without levels, reading `context` beyond its window.
fn pwp_model_reading(context: InputContext) -> PwpModel {
    let mut spec = paper_architecture(SUBSTANCES, ELECTRODES);
    spec.inputs += context.extra_inputs();
    let mlp = ResidualMlp::init(spec, &mut Rng::seed_from_u64(1));
    let mut card = PwpCard::new(
        spec,
        (0..SUBSTANCES).map(|i| format!("substance{i}")).collect(),
        Normalization {
            mean: vec![700.0; ELECTRODES],
            std: vec![20.0; ELECTRODES],
        },
        TrainingInfo::untrained("synthetic (benches/forward.rs)", 1),
    );
    if !context.is_empty() {
        card.kind.input_reference = InputReference::Rest { levels: None };
        card.kind.context = context;
    }
    card.validate().expect("bench card");
    PwpModel { mlp, card }
}

/// Sum of every value, 32 independent lanes (vectorizable, memory-bound).
fn stream_sum(values: &[f32]) -> f32 {
    let mut acc = [0.0f32; 32];
    let chunks = values.chunks_exact(32);
    let tail: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += *v;
        }
    }
    acc.iter().sum::<f32>() + tail
}

fn forward(c: &mut Criterion) {
    let model = pwp_model();
    let mut predictor = PwpPredictor::new(model, 1);
    let mut rng = Rng::seed_from_u64(2);
    let window: Vec<f32> = (0..predictor.window_len())
        .map(|_| (550.0 + 350.0 * rng.uniform_f32()).round())
        .collect();
    c.bench_function("pwp_forward_batch1", |b| {
        b.iter(|| predictor.predict(black_box(&window), black_box(2)))
    });
    let mut f16 = PwpPredictor::new(pwp_model().converted(WeightsDtype::F16), 1);
    c.bench_function("pwp_f16_forward_batch1", |b| {
        b.iter(|| f16.predict(black_box(&window), black_box(2)))
    });

    let history = HistorySpec {
        blocks: 16,
        block_samples: 20,
    };
    let mut with_context = PwpPredictor::new(
        pwp_model_reading(InputContext {
            wrist_deg: Some(ScalarNorm {
                mean: 60.0,
                std: 40.0,
            }),
            history: Some(history),
        }),
        1,
    );
    with_context.set_rest_level(&[700.0; ELECTRODES]);
    let mut past = PastSamples::new(history.samples() + 10);
    for k in 0..history.samples() + 10 {
        past.push(&window[(k % 10) * ELECTRODES..(k % 10 + 1) * ELECTRODES]);
    }
    let mut ctx = WindowContext::at_rest(&[700.0; ELECTRODES]);
    c.bench_function("pwp_context_forward_batch1", |b| {
        b.iter(|| {
            with_context.fill_history(&mut ctx, black_box(&past), 10);
            ctx.wrist_deg = black_box(80.0);
            with_context.predict_with(black_box(&window), &ctx, black_box(2))
        })
    });

    let spec = MlpSpec {
        inputs: 2000,
        embedding: None,
        hidden: 256,
        blocks: 4,
        outputs: 81,
        output_relu: false,
        dropout: 0.0,
    };
    let classifier = ResidualMlp::init(spec, &mut Rng::seed_from_u64(3));
    let mut ws = MlpWorkspace::new(&spec, 1);
    let x: Vec<f32> = (0..spec.inputs).map(|_| rng.normal() as f32).collect();
    c.bench_function("classifier_forward_batch1", |b| {
        b.iter(|| {
            let y = classifier.forward(&mut ws, black_box(&x), &[], 1);
            black_box(y[0])
        })
    });

    // The predictor's own parameter buffer, the one its forward reads.
    let params = predictor.model().mlp.params();
    println!(
        "weights_stream_baseline reads the PWP's {} parameters ({:.2} MB); the classifier has \
         {} ({:.2} MB)",
        params.len(),
        (params.len() * 4) as f64 / 1e6,
        spec.param_count(),
        (spec.param_count() * 4) as f64 / 1e6
    );
    c.bench_function("weights_stream_baseline", |b| {
        b.iter(|| stream_sum(black_box(params)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = forward
}
criterion_main!(benches);
