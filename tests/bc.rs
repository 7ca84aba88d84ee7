//! The behaviour-cloning baseline: its demonstrations, its loss, its inference, its place in
//! the control tick, and its model files.

mod ideal_arm;

use ideal_arm::IdealArm;
use robocap::bc::demos::{find_demo, label_at, stop_tick_of, write_demos, DemoConfig};
use robocap::bc::{paper_architecture, BcCard, BcModel, BcPolicy};
use robocap::dataset::{ArmPhase, Dataset};
use robocap::feed::lockstep::{self, LockstepConfig};
use robocap::nn::{EmbeddingSpec, MlpSpec, ResidualMlp, TrainCache};
use robocap::pwp::{card_path, Normalization, TrainingInfo};
use robocap::rng::Rng;
use robocap::sim::pour::record_pour;
use robocap::sim::{Substance, World, WorldConfig};
use robocap::stop::bc_controller;
use robocap::train::bc::loss::weighted_bce;
use robocap_controller::{
    ArmCommand, ArmEvent, ControlConfig, Controller, JawSample, Phase, Reason, TickInputs,
    TickOutputs, TICK_NS, WINDOW_LEN,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::hint::black_box;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

// ---------------------------------------------------------------------------------------------
// A counting allocator per thread. The checks below run the policy and the tick on the test's
// own thread; neither spawns a thread (faer runs with `Par::Seq`), so this thread's count is the
// whole count, and the other tests of this binary, on their own threads, cannot disturb it.

thread_local! {
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

struct ThreadCountingAllocator;

fn count_one() {
    let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is forwarded unchanged to `System`, which upholds the contract; the
// counter is a const-initialized thread-local `Cell` without destructor, which never allocates.
unsafe impl GlobalAlloc for ThreadCountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: our caller meets `GlobalAlloc::alloc`'s contract for `layout`, which is
        // exactly what `System.alloc` requires.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: our caller meets `alloc_zeroed`'s contract for `layout`, which is exactly what
        // `System.alloc_zeroed` requires.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: `ptr` was allocated by us with `layout`, that is by `System` (every allocation
        // is forwarded there), and our caller meets `realloc`'s contract for `new_size`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by us with `layout`, that is by `System` (every allocation
        // is forwarded there), and is not used again.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: ThreadCountingAllocator = ThreadCountingAllocator;

fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.with(|c| c.get())
}

// ---------------------------------------------------------------------------------------------

fn shipped_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/bc.safetensors")
}

fn shipped() -> BcModel {
    static MODEL: OnceLock<BcModel> = OnceLock::new();
    MODEL
        .get_or_init(|| BcModel::load(&shipped_path()).expect("the shipped BC model loads"))
        .clone()
}

/// An untrained BC model of the paper's shape whose output bias is `bias` (a large negative
/// bias: never rotate back; a large positive one: rotate back at once).
fn synthetic(bias: f32) -> BcModel {
    let spec = paper_architecture(5, 10);
    let mut mlp = ResidualMlp::init(spec, &mut Rng::seed_from_u64(3));
    let slot = spec
        .tensors()
        .into_iter()
        .find(|t| t.name == "out.bias")
        .unwrap();
    mlp.params_mut()[slot.range()][0] = bias;
    let card = BcCard::new(
        spec,
        ["lentils", "oil", "rice", "vinegar", "water"]
            .map(String::from)
            .to_vec(),
        Normalization {
            mean: vec![650.0; 10],
            std: vec![20.0; 10],
        },
        TrainingInfo::untrained("synthetic (tests/bc.rs)", 3),
    );
    card.validate().unwrap();
    BcModel { mlp, card }
}

#[test]
fn demos_meet_the_criterion_and_labels_switch_at_the_rotate_back_tick() {
    let cfg = DemoConfig {
        substances: vec![Substance::Water, Substance::Rice],
        targets_g: vec![50.0, 125.0],
        per_target: 1,
        ..DemoConfig::default()
    };
    let mut demos = Vec::new();
    for &s in &cfg.substances {
        for &t in &cfg.targets_g {
            let d = find_demo(&cfg, s, t, 0).unwrap();
            assert!(
                d.error_g() <= cfg.tolerance_g,
                "{}: final {} g for {} g",
                d.trial.id,
                d.final_g,
                t
            );
            assert!(d.trial.meta.fill_g.unwrap() >= t + 20.0);
            let m = &d.trial.meta;
            assert_eq!(m.target_g, Some(t));
            assert_eq!(m.stop_s, Some(d.stop_tick as f64 / 100.0));
            assert!((m.final_g.unwrap() - d.final_g).abs() < 1e-3);
            assert_eq!(stop_tick_of(&d.trial), Some(d.stop_tick));

            // The arm turns back exactly at the rotate-back tick, and the label with it.
            let arm = d.trial.arm.as_ref().unwrap();
            let k = d.stop_tick;
            assert_eq!(arm.phase[k - 1], Some(ArmPhase::Forward));
            assert_eq!(arm.phase[k], Some(ArmPhase::Back));
            assert_eq!(label_at(k - 1, k), 0.0);
            assert_eq!(label_at(k, k), 1.0);
            assert_eq!(label_at(k + 5, k), 1.0);

            // The window labeled first "rotate back" is a forward state: the same pour never
            // rotating back reads the very same counts up to and including that sample.
            let mut forward = d.config.clone();
            forward.rotate_back_at_s = None;
            forward.record_s = k as f64 / 100.0 + 0.5;
            let never_back = record_pour(&forward).trial;
            assert_eq!(
                &never_back.capacitance.counts[k - 9..=k],
                &d.trial.capacitance.counts[k - 9..=k],
                "{}",
                d.trial.id
            );
            demos.push(d);
        }
    }
    // Stops are later for more grams.
    assert!(demos[0].stop_tick < demos[1].stop_tick);
    assert!(demos[2].stop_tick < demos[3].stop_tick);

    // Written and read back as a pour dataset with the labels' source intact.
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("demos");
    write_demos(&root, &cfg, &demos).unwrap();
    let ds = Dataset::load(&root).unwrap();
    // Each demonstration and its late twin.
    assert_eq!(ds.trials.len(), 8);
    for d in &demos {
        let t = ds.trial(&d.trial.id).unwrap();
        assert_eq!(stop_tick_of(t), Some(d.stop_tick));
        assert_eq!(t.meta.target_g, Some(d.target_g));
    }
}

/// Finite differences in f64 of the weighted BCE, against its analytic gradient, both for the
/// loss alone and through a small residual MLP with one output.
#[test]
fn bce_gradient_matches_finite_differences() {
    let mut rng = Rng::seed_from_u64(9);
    let n = 24;
    let logits: Vec<f32> = (0..n).map(|i| (i as f32 - 12.0) * 0.6).collect();
    let labels: Vec<f32> = (0..n).map(|i| (i % 3 == 0) as u8 as f32).collect();
    let weights: Vec<f32> = (0..n).map(|_| 0.5 + 3.0 * rng.uniform_f32()).collect();
    let mut grad = vec![0.0; n];
    weighted_bce(&logits, &labels, &weights, Some(&mut grad));
    let eps = 1e-2f32;
    for i in 0..n {
        let mut up = logits.clone();
        up[i] += eps;
        let mut down = logits.clone();
        down[i] -= eps;
        let numeric = (weighted_bce(&up, &labels, &weights, None)
            - weighted_bce(&down, &labels, &weights, None))
            / (2.0 * f64::from(eps));
        assert!(
            (f64::from(grad[i]) - numeric).abs() < 1e-4 * numeric.abs().max(1.0),
            "logit {i}: analytic {} vs numeric {numeric}",
            grad[i]
        );
    }
    // Large logits: finite loss and gradient.
    let big = [60.0f32, -60.0, 90.0];
    let mut g = [0.0f32; 3];
    let l = weighted_bce(&big, &[0.0, 1.0, 1.0], &[1.0; 3], Some(&mut g));
    assert!((l - 40.0).abs() < 1e-6, "{l}");
    assert!(g.iter().all(|v| v.is_finite()));

    // Through the network: dL/dparams from backward against central differences.
    let spec = MlpSpec {
        inputs: 5,
        embedding: Some(EmbeddingSpec { rows: 2, dim: 2 }),
        hidden: 6,
        blocks: 2,
        outputs: 1,
        output_relu: false,
        dropout: 0.0,
    };
    let mlp = ResidualMlp::init(spec, &mut Rng::seed_from_u64(4));
    let batch = 6;
    let x: Vec<f32> = (0..batch * 5).map(|_| rng.normal() as f32).collect();
    let rows = [0, 1, 1, 0, 1, 0];
    let y = [0.0, 1.0, 0.0, 1.0, 1.0, 0.0];
    let w = [1.0, 4.0, 1.0, 4.0, 4.0, 1.0];
    let loss = |params: &[f32]| {
        let m = ResidualMlp::from_params(spec, params.to_vec());
        let mut cache = TrainCache::default();
        let z = m.forward_train(
            &mut cache,
            &x,
            &rows,
            batch,
            false,
            &mut Rng::seed_from_u64(0),
        );
        weighted_bce(z, &y, &w, None)
    };
    let mut cache = TrainCache::default();
    let z = mlp
        .forward_train(
            &mut cache,
            &x,
            &rows,
            batch,
            false,
            &mut Rng::seed_from_u64(0),
        )
        .to_vec();
    let mut dz = vec![0.0; batch];
    weighted_bce(&z, &y, &w, Some(&mut dz));
    let mut grads = vec![0.0; spec.param_count()];
    mlp.backward(&mut grads, &mut cache, &dz, &rows);
    let params = mlp.params().to_vec();
    let mut bad = 0;
    for i in 0..params.len() {
        let h = 1e-2f32;
        let mut p = params.clone();
        p[i] += h;
        let up = loss(&p);
        p[i] -= 2.0 * h;
        let down = loss(&p);
        let numeric = (up - down) / (2.0 * f64::from(h));
        if (f64::from(grads[i]) - numeric).abs() > 2e-3 + 2e-2 * numeric.abs() {
            bad += 1;
        }
    }
    // ReLU kinks can spoil a few central differences; nearly all must agree.
    assert!(
        bad * 100 <= params.len(),
        "{bad} of {} parameter gradients disagree",
        params.len()
    );
}

#[test]
fn policy_inference_and_bc_ticks_allocate_nothing() {
    // The counter counts on this thread.
    let before = thread_allocations();
    drop(black_box(vec![1u8; 64]));
    assert!(
        thread_allocations() > before,
        "the counting allocator counts"
    );

    let mut policy = BcPolicy::new(shipped()).unwrap();
    let mut rng = Rng::seed_from_u64(5);
    let windows: Vec<[f32; WINDOW_LEN]> = (0..64)
        .map(|_| core::array::from_fn(|_| (550.0 + 350.0 * rng.uniform_f32()).round()))
        .collect();
    // Warm-up: faer may set up thread-local scratch on its first call.
    let p0 = policy.rotate_back_probability(&windows[0], 0, 100.0);
    assert!((0.0..=1.0).contains(&p0));
    let before = thread_allocations();
    let mut checksum = 0.0f64;
    for k in 0..10_000 {
        let p = black_box(policy.rotate_back_probability(
            black_box(&windows[k % 64]),
            black_box(k % 5),
            black_box(50.0 + (k % 4) as f32 * 25.0),
        ));
        checksum += f64::from(p);
    }
    let during = thread_allocations() - before;
    assert!(checksum.is_finite());
    assert_eq!(during, 0, "10,000 policy calls made {during} allocations");

    // The tick with the BC rule, on a synthetic feed: a policy that never says "back", so it
    // runs on every forward tick (17 s of ticks: the wrist stays short of 180 deg).
    let cfg = ControlConfig {
        pour_time_limit_s: 1e4,
        max_angle_deg: 180.0,
        ..ControlConfig::default()
    };
    let mut c = bc_controller(&synthetic(-50.0), "water", 100.0, cfg).unwrap();
    let mut feed = Feed::default();
    for _ in 0..200 {
        feed.tick(&mut c);
    }
    assert_eq!(c.phase(), Phase::Forward);
    let before = thread_allocations();
    for _ in 0..1_500 {
        black_box(feed.tick(&mut c));
    }
    let during = thread_allocations() - before;
    assert_eq!(c.phase(), Phase::Forward, "{:?}", c.transitions());
    assert_eq!(during, 0, "1,500 BC ticks made {during} allocations");
}

/// Both jaws every tick, an arm in velocity mode that reports its integrated wrist angle and
/// acknowledges each command on the next tick, as a [`robocap_controller::Feed`]. Every buffer
/// is a fixed array.
struct Feed {
    k: u64,
    arm: IdealArm,
    jaws: [[JawSample; 1]; 2],
    events: [ArmEvent; 2],
}

impl Default for Feed {
    fn default() -> Self {
        let (report, _) = IdealArm::default().tick(0);
        Feed {
            k: 0,
            arm: IdealArm::default(),
            jaws: Default::default(),
            events: [report; 2],
        }
    }
}

impl Feed {
    fn tick(&mut self, c: &mut Controller) -> Option<ArmCommand> {
        let (out, _) = robocap_controller::step(c, self).expect("never runs out");
        out.command
    }
}

impl robocap_controller::Feed for Feed {
    fn next(&mut self, _c: &Controller) -> Option<TickInputs<'_>> {
        self.k += 1;
        let (k, now) = (self.k, 3_600_000_000_000 + self.k * TICK_NS);
        let counts = core::array::from_fn(|e| 600 + ((k * 7 + e as u64) % 9) as u16);
        self.jaws = JawSample::pair_at(&counts, now).map(|s| [s]);
        // A fixed pair of events (the report twice when nothing is acknowledged): no Vec.
        let (report, ack) = self.arm.tick(now);
        self.events = [report, ack.unwrap_or(report)];
        Some(TickInputs {
            now_ns: now,
            jaws: [&self.jaws[0], &self.jaws[1]],
            arm: &self.events,
            interrupt: false,
        })
    }

    fn apply(&mut self, _c: &Controller, out: &TickOutputs) -> ControlFlow<()> {
        self.arm.obey(out.command);
        ControlFlow::Continue(())
    }
}

#[test]
fn a_policy_that_says_back_turns_the_wrist_back_on_its_first_forward_tick() {
    let mut c = bc_controller(&synthetic(50.0), "rice", 75.0, ControlConfig::default()).unwrap();
    let mut feed = Feed::default();
    let mut forward_ticks = 0;
    for _ in 0..2_000 {
        feed.tick(&mut c);
        forward_ticks += usize::from(c.phase() == Phase::Forward);
        if c.is_finished() {
            break;
        }
    }
    assert_eq!(c.phase(), Phase::Done, "{:?}", c.transitions());
    assert_eq!(forward_ticks, 1, "one tick forward, then back");
    let t = c.transitions()[1];
    assert_eq!((t.from, t.to), (Phase::Forward, Phase::Back));
    match t.reason {
        Reason::PolicyBack { probability } => assert!(probability > 0.99, "{probability}"),
        r => panic!("rotate-back for {r}"),
    }
    assert!(t.to_string().contains("BC policy"), "{t}");
    // The BC controller carries the target as its plan and runs no PWP.
    let o = c.outcome();
    assert_eq!(o.plan.target_g, 75.0);
    assert_eq!(o.final_estimate_g, 0.0);
}

#[test]
fn construction_refuses_what_cannot_work() {
    let m = synthetic(0.0);
    let e = bc_controller(&m, "honey", 50.0, ControlConfig::default())
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("honey") && e.to_string().contains("water"),
        "{e}"
    );
    let e = bc_controller(&m, "water", 0.0, ControlConfig::default())
        .err()
        .unwrap();
    assert!(e.to_string().contains("target"), "{e}");
    // A substance row out of the model and a rule without its model are no longer
    // representable: the rule finds its row by name, and the controller takes a built rule.
    let bad = ControlConfig {
        forward_deg_s: -1.0,
        ..ControlConfig::default()
    };
    let e = bc_controller(&m, "water", 50.0, bad).err().unwrap();
    assert!(e.to_string().contains("control.forward_deg_s"), "{e}");
}

#[test]
fn a_lockstep_pour_with_the_shipped_model_stops_by_the_policy() {
    let model = shipped();
    let c = bc_controller(&model, "water", 75.0, ControlConfig::default()).unwrap();
    let world = World::new(WorldConfig {
        substance: Substance::Water,
        seed: 21,
        ..WorldConfig::default()
    });
    let pour = lockstep::run(c, world, &LockstepConfig::default());
    assert_eq!(pour.outcome.phase, Phase::Done, "{:?}", pour.outcome);
    let back: Vec<_> = pour
        .log
        .ticks
        .iter()
        .filter_map(|r| r.transition)
        .filter(|t| t.from == Phase::Forward)
        .collect();
    assert_eq!(back.len(), 1);
    assert!(
        matches!(back[0].reason, Reason::PolicyBack { probability } if probability > 0.5),
        "{}",
        back[0]
    );
    let g = pour.log.settled_scale_g().unwrap();
    assert!(g > 10.0 && g < 145.0, "settled {g} g");
}

/// Two short runs on the same demonstrations and seed give identical weights, and the model
/// they write loads and decides.
#[test]
fn training_is_deterministic_and_its_model_loads() {
    use robocap::train::bc::{train_bc, BcTrainConfig, BcTrainJob};
    let cfg = DemoConfig {
        substances: vec![Substance::Water],
        targets_g: vec![50.0, 100.0],
        per_target: 3,
        after_s: 0.5,
        ..DemoConfig::default()
    };
    let demos: Vec<_> = [50.0, 100.0]
        .iter()
        .flat_map(|&t| (0..3).map(move |k| (t, k)))
        .map(|(t, k)| find_demo(&cfg, Substance::Water, t, k).unwrap())
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("demos");
    write_demos(&root, &cfg, &demos).unwrap();
    let ds = Dataset::load(&root).unwrap();
    let config = BcTrainConfig {
        epochs: 2,
        near_ticks: 40,
        far_stride: 40,
        after_ticks: 40,
        val_fraction: 0.34,
        ..BcTrainConfig::default()
    };
    let run = || {
        train_bc(BcTrainJob {
            dataset: &ds,
            dataset_label: "demos".into(),
            config: config.clone(),
            log_path: None,
            progress: false,
        })
        .unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!(a.model.mlp.params(), b.model.mlp.params());
    assert_eq!(a.epochs.len(), 2);
    let card = &a.model.card;
    assert_eq!(card.substances, vec!["water".to_string()]);
    assert_eq!(card.training.train_trials.len(), 4);
    assert_eq!(card.training.validation_trials.len(), 2);
    assert!(card
        .training
        .train_trials
        .iter()
        .all(|id| !id.ends_with("-late")));
    let path = dir.path().join("bc.safetensors");
    a.model.save(&path).unwrap();
    let mut policy = BcPolicy::new(BcModel::load(&path).unwrap()).unwrap();
    let window = [650.0f32; WINDOW_LEN];
    let p = policy.rotate_back_probability(&window, 0, 50.0);
    assert!((0.0..=1.0).contains(&p), "{p}");
}

#[test]
fn loading_checks_the_card_and_every_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("bc.safetensors");
    let model = shipped();
    model.save(&good).unwrap();
    let back = BcModel::load(&good).unwrap();
    assert_eq!(back.mlp.params(), model.mlp.params());
    assert_eq!(back.card, model.card);

    // A card whose architecture disagrees with the weights: the tensor and both shapes named.
    let narrow = dir.path().join("narrow.safetensors");
    std::fs::copy(&good, &narrow).unwrap();
    let mut card = model.card.clone();
    card.architecture.hidden = 128;
    std::fs::write(card_path(&narrow), serde_json::to_string(&card).unwrap()).unwrap();
    let e = BcModel::load(&narrow).unwrap_err().to_string();
    assert!(
        e.contains("narrow.safetensors")
            && e.contains("projection.weight")
            && e.contains("[256, 151]")
            && e.contains("[128, 151]"),
        "{e}"
    );

    // A card of the wrong output width or kind is refused before the weights are read.
    let mut card = model.card.clone();
    card.architecture.outputs = 3;
    std::fs::write(card_path(&narrow), serde_json::to_string(&card).unwrap()).unwrap();
    let e = BcModel::load(&narrow).unwrap_err().to_string();
    assert!(
        e.contains("narrow.json") && e.contains("architecture.outputs is 3"),
        "{e}"
    );

    let pwp = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/pwp.safetensors");
    let e = BcModel::load(&pwp).unwrap_err().to_string();
    assert!(e.contains("pwp.json") && e.contains("expected `bc`"), "{e}");
}

/// The quick closed-loop measurement (`cargo test --release --test bc -- --ignored
/// --nocapture`): 5 pours (`$BC_REPEATS`) each of water and rice at 50 and 100 g (with
/// `BC_ALL=1`: the five substances at 50, 75, 100 and 125 g) with the shipped model (or the one
/// in `$BC_MODEL`), the error on the scale's settled weight. Fill 150 g; seeds unlike the
/// demonstrations'.
#[test]
#[ignore = "a measurement, not a check: prints the BC pour errors"]
fn measure_bc_pour_error() {
    let path = std::env::var_os("BC_MODEL").map_or_else(shipped_path, PathBuf::from);
    let model = BcModel::load(&path).unwrap();
    let repeats: u64 = std::env::var("BC_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let all = std::env::var_os("BC_ALL").is_some();
    let substances: Vec<Substance> = if all {
        ["water", "vinegar", "oil", "rice", "lentils"]
            .iter()
            .map(|s| s.parse().unwrap())
            .collect()
    } else {
        vec![Substance::Water, Substance::Rice]
    };
    let targets: Vec<f64> = if all {
        vec![50.0, 75.0, 100.0, 125.0]
    } else {
        vec![50.0, 100.0]
    };
    let mut errors = Vec::new();
    for &substance in &substances {
        for &target in &targets {
            for r in 0..repeats {
                let c = bc_controller(&model, substance.name(), target, ControlConfig::default())
                    .unwrap();
                let world = World::new(WorldConfig {
                    substance,
                    seed: 1000 + r * 17 + target as u64,
                    fill_g: 150.0,
                    iteration: r as u32,
                    ..WorldConfig::default()
                });
                let pour = lockstep::run(c, world, &LockstepConfig::default());
                let g = pour.log.settled_scale_g().unwrap_or(f64::NAN);
                let reason = pour
                    .log
                    .ticks
                    .iter()
                    .filter_map(|t| t.transition)
                    .find(|t| t.from == Phase::Forward)
                    .map(|t| t.to_string())
                    .unwrap_or_default();
                println!(
                    "{:8} {:5.0} g  r{r}: settled {:6.1} g  error {:+6.1} g  ({})",
                    substance.name(),
                    target,
                    g,
                    g - target,
                    reason.trim()
                );
                errors.push((substance, target, g - target));
            }
        }
    }
    let mean = |f: &dyn Fn(&(Substance, f64, f64)) -> bool| {
        let v: Vec<f64> = errors.iter().filter(|e| f(e)).map(|e| e.2.abs()).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    for &s in &substances {
        println!("{}: mean |error| {:.1} g", s.name(), mean(&|e| e.0 == s));
        for &t in &targets {
            println!(
                "{} {t} g: mean |error| {:.1} g",
                s.name(),
                mean(&|e| e.0 == s && e.1 == t)
            );
        }
    }
    let signed = errors.iter().map(|e| e.2).sum::<f64>() / errors.len() as f64;
    println!(
        "BC mean |error| over {} pours: {:.1} g (mean signed {signed:+.1} g)",
        errors.len(),
        mean(&|_| true)
    );
}
