//! Proof that PWP inference allocates nothing: a counting global allocator sees every
//! `alloc`, `alloc_zeroed` and `realloc` of every thread of this test binary, and 10,000
//! predictions after a warm-up must add none.
//!
//! Why one `#[test]` holds both checks: the counter is global, so anything else running in the
//! process while the loop is measured would be counted too. libtest runs each test on its own
//! thread, and a second test's thread start-up, or the harness reporting its result, can land
//! inside the measured window (a mutex between tests does not cover either: they happen outside
//! the test functions). With a single test the harness' main thread only waits on a channel
//! until it finishes, so the global count over the window is exactly the count of the loop
//! (and of any thread it might spawn). The counter itself is proven first, in the same test, on
//! this thread and on a spawned one.

use std::hint::black_box;

use robocap::nn::{ResidualMlp, WeightsDtype};
use robocap::pwp::{
    paper_architecture, InputReference, Normalization, PwpCard, PwpModel, PwpPredictor,
    TrainingInfo,
};
use robocap::rng::Rng;

mod counting_alloc;

use counting_alloc::allocations;

#[global_allocator]
static GLOBAL: counting_alloc::CountingAllocator = counting_alloc::CountingAllocator;

const SUBSTANCES: usize = 5;
const ELECTRODES: usize = 10;
const CALLS: usize = 10_000;

/// A predictor of absolute counts (the paper's) or, with `rest`, of counts relative to the
/// pour's resting level plus the level, its weights stored as `dtype` (f16 and bf16 run the
/// 16-bit kernel, not faer).
fn predictor(rest: bool, dtype: WeightsDtype) -> PwpPredictor {
    let mut spec = paper_architecture(SUBSTANCES, ELECTRODES);
    let reference = if rest {
        InputReference::Rest {
            levels: Some(Normalization {
                mean: vec![700.0; ELECTRODES],
                std: vec![25.0; ELECTRODES],
            }),
        }
    } else {
        InputReference::Absolute
    };
    spec.inputs += reference.extra_inputs(ELECTRODES);
    let mut rng = Rng::seed_from_u64(11);
    let mlp = ResidualMlp::init(spec, &mut rng);
    let mut card = PwpCard::new(
        spec,
        (0..SUBSTANCES).map(|i| format!("substance{i}")).collect(),
        Normalization {
            mean: (0..ELECTRODES).map(|e| 650.0 + 20.0 * e as f32).collect(),
            std: (0..ELECTRODES).map(|e| 8.0 + 3.0 * e as f32).collect(),
        },
        TrainingInfo::untrained("synthetic (tests/pwp_forward_alloc.rs)", 11),
    );
    card.kind.input_reference = reference;
    card.validate().unwrap();
    PwpPredictor::new(PwpModel { mlp, card }.converted(dtype), 1)
}

#[test]
fn pwp_predict_allocates_nothing_and_the_counter_works() {
    counting_alloc::assert_it_counts();

    for rest in [false, true] {
        predicts_allocate_nothing(predictor(rest, WeightsDtype::F32));
    }
    for dtype in [WeightsDtype::F16, WeightsDtype::Bf16] {
        let p = predictor(true, dtype);
        assert!(
            p.weights_path().starts_with(dtype.name()),
            "{}",
            p.weights_path()
        );
        predicts_allocate_nothing(p);
    }
}

/// 10,000 predictions after a warm-up, the resting level set anew every 100 (as pours come
/// and go), allocate nothing.
fn predicts_allocate_nothing(mut predictor: PwpPredictor) {
    let n = predictor.window_len();
    // Inputs prepared before measuring: 64 distinct windows, cycled, and varying substances.
    let mut rng = Rng::seed_from_u64(5);
    let windows: Vec<f32> = (0..64 * n)
        .map(|_| (550.0 + 350.0 * rng.uniform_f32()).round())
        .collect();
    let substances: Vec<usize> = (0..CALLS).map(|_| rng.below(SUBSTANCES)).collect();

    // Warm-up: faer may set up thread-local scratch on its first call.
    let warm_before = allocations();
    let warm = predictor.predict(&windows[..n], 0);
    let warm_allocations = allocations() - warm_before;
    assert!(warm.is_finite());

    let before = allocations();
    let mut checksum = 0.0f64;
    let mut all_finite = true;
    for (k, &substance) in substances.iter().enumerate() {
        let w = &windows[(k % 64) * n..(k % 64 + 1) * n];
        if k % 100 == 0 {
            predictor.set_rest_level(black_box(&w[..ELECTRODES]));
        }
        let out = black_box(predictor.predict(black_box(w), black_box(substance)));
        all_finite &= out.is_finite();
        checksum += f64::from(out.dw_g) + f64::from(out.o_start_s) + f64::from(out.o_end_s);
    }
    let during = allocations() - before;
    black_box(checksum);
    let kind = if predictor.needs_rest_level() {
        "rest-referenced"
    } else {
        "absolute"
    };
    let path = predictor.weights_path();
    println!(
        "{kind}, {path}: warm-up predict: {warm_allocations} allocations; {CALLS} measured predicts: {during}"
    );

    assert!(all_finite, "a prediction was not finite");
    assert!(
        checksum.is_finite() && checksum != 0.0,
        "checksum {checksum}"
    );
    assert_eq!(
        during,
        0,
        "{kind}, {path}: {CALLS} predictions made {during} allocations (all threads), {:.3} per call",
        during as f64 / CALLS as f64
    );
}
