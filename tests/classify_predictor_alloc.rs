//! Proof that classifying a closing allocates nothing, for both networks: a counting global
//! allocator sees every allocation of every thread of this test binary, and 2,000
//! classifications after a warm-up must add none. One `#[test]` only, for the reason
//! tests/pwp_forward_alloc.rs gives (another test's thread would be counted too); the counter
//! is proven in the same test.

use robocap::classify::{
    robocap_architecture, ClassList, ClassifierCard, ClassifierModel, ClassifierNet,
    ClassifierNetwork, ClassifierPredictor, SlurpNet, SlurpSpec, SplitInfo, SplitKind,
    Standardization, StandardizationScope,
};
use robocap::nn::ResidualMlp;
use robocap::pwp::TrainingInfo;
use robocap::rng::Rng;
use std::hint::black_box;

mod counting_alloc;

use counting_alloc::allocations;

#[global_allocator]
static GLOBAL: counting_alloc::CountingAllocator = counting_alloc::CountingAllocator;

const CALLS: usize = 2_000;

fn classes() -> ClassList {
    ClassList {
        containers: (0..9).map(|i| format!("container{i}")).collect(),
        substances: (0..9).map(|i| format!("substance{i}")).collect(),
    }
}

fn card(network: ClassifierNetwork, inputs: usize) -> ClassifierCard {
    ClassifierCard::new(
        network,
        classes(),
        Standardization {
            scope: StandardizationScope::PerElectrode,
            mean: (0..inputs)
                .map(|j| 600.0 + (j % 10) as f32 * 10.0)
                .collect(),
            std: (0..inputs).map(|j| 20.0 + (j % 10) as f32).collect(),
        },
        SplitInfo {
            kind: SplitKind::All,
            seed: 0,
            test_fraction: None,
            held_out_day: None,
            test_trials: Vec::new(),
        },
        TrainingInfo::untrained("synthetic (tests/classify_predictor_alloc.rs)", 0),
    )
}

fn predictors() -> Vec<ClassifierPredictor> {
    let mut rng = Rng::seed_from_u64(8);
    let spec = robocap_architecture(2000, 81, 0.0);
    let robocap = ClassifierModel {
        net: ClassifierNet::Robocap(ResidualMlp::init(spec, &mut rng)),
        card: card(ClassifierNetwork::Robocap { architecture: spec }, 2000),
    };
    let slurp_spec = SlurpSpec::paper(4000, 9, 9);
    let slurp = ClassifierModel {
        net: ClassifierNet::Slurp(SlurpNet::init(slurp_spec.clone(), &mut rng)),
        card: card(ClassifierNetwork::Slurp(slurp_spec), 4000),
    };
    vec![
        ClassifierPredictor::new(robocap),
        ClassifierPredictor::new(slurp),
    ]
}

fn check_counter_sees_allocations() {
    let before = allocations();
    let v = black_box(vec![0u8; 10]);
    assert!(allocations() > before, "counter missed vec![0u8; 10]");
    drop(v);
    let other = std::thread::spawn(|| {
        let before = allocations();
        drop(black_box(vec![1u32; 100]));
        allocations() - before
    })
    .join()
    .unwrap();
    assert!(other >= 1, "counter missed an allocation on another thread");
}

#[test]
fn classify_allocates_nothing_for_either_network_and_the_counter_works() {
    check_counter_sees_allocations();
    let mut rng = Rng::seed_from_u64(5);
    let closings: Vec<Vec<[f32; 10]>> = (0..16)
        .map(|_| {
            (0..200)
                .map(|_| std::array::from_fn(|_| (550.0 + 200.0 * rng.uniform_f32()).round()))
                .collect()
        })
        .collect();
    for mut p in predictors() {
        let name = p.card().network.name();
        // Warm-up: faer may set up thread-local scratch on its first call.
        assert!(p.classify(&closings[0]).is_ok());
        let before = allocations();
        let mut checksum = 0.0f64;
        for k in 0..CALLS {
            let r = p.classify(black_box(&closings[k % 16])).unwrap();
            let best = black_box(r.best());
            checksum += f64::from(best.probability) + r.top(3).len() as f64;
        }
        let during = allocations() - before;
        println!("{name}: {CALLS} classifications, {during} allocations");
        assert!(checksum.is_finite() && checksum > 0.0, "{checksum}");
        assert_eq!(
            during, 0,
            "{name}: {CALLS} classifications made {during} allocations"
        );
    }
}
