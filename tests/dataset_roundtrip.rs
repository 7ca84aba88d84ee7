//! Round trips of the `robocap-dataset/1` layout: what is written is read back identical, for
//! synthetic pour and grasp datasets that exercise every optional part of the format, and for
//! the real recordings in `robocap-pours-2023`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use robocap::dataset::{
    ArmPhase, ArmSeries, Capacitance, Dataset, DatasetInfo, DatasetWriter, ExtraColumns, Trial,
    TrialKind, TrialMeta, WeightSeries, ELECTRODES, FORMAT,
};
use serde_json::json;

/// Deterministic pseudo-random numbers (xorshift), so failures reproduce.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn pour_trial(id: &str, substance: &str, rows: usize, rng: &mut Rng) -> Trial {
    // Times that are not "nice" decimals: i * 0.01 accumulates rounding, plus 0.1 + 0.2.
    let t_s: Vec<f64> = (0..rows).map(|i| i as f64 * 0.01 + (0.1 + 0.2)).collect();
    let counts: Vec<[f32; ELECTRODES]> = (0..rows)
        .map(|i| {
            let mut c = [0f32; ELECTRODES];
            for (e, x) in c.iter_mut().enumerate() {
                // Whole touchRead counts (written as `602`): the reader refuses others.
                *x = if e % 3 == 0 {
                    (600.0 + 50.0 * rng.next()).round() as f32
                } else {
                    (600 + i + e) as f32
                };
            }
            c
        })
        .collect();
    let mut capacitance = Capacitance::new(t_s.clone(), counts);
    capacitance.extra = ExtraColumns {
        names: vec!["board_temp_c".into(), "note".into()],
        values: vec![
            (0..rows)
                .map(|i| format!("{:.2}", 21.0 + i as f64 / 1000.0))
                .collect(),
            (0..rows)
                .map(|i| match i % 4 {
                    0 => String::new(),
                    1 => "a, comma".into(),
                    2 => "say \"hi\"\nand a newline\r\n".into(),
                    _ => " padded ".into(),
                })
                .collect(),
        ],
    };
    let grams: Vec<f64> = (0..rows)
        .map(|i| (i as f64 / rows as f64) * 150.0 * rng.next())
        .collect();
    let mut weight = WeightSeries::new(t_s.clone(), grams);
    weight.extra.push(
        "raw",
        (0..rows).map(|i| format!("{}", 8_000_000 + i)).collect(),
    );
    let arm_rows = rows / 2;
    let arm = ArmSeries {
        t_s: (0..arm_rows).map(|i| i as f64 * 0.02 + 0.1).collect(),
        angle_deg: (0..arm_rows)
            .map(|i| 123.5 * i as f64 / arm_rows as f64)
            .collect(),
        phase: (0..arm_rows)
            .map(|i| match i * 3 / arm_rows {
                0 => Some(ArmPhase::Forward),
                1 => None,
                _ => Some(ArmPhase::Back),
            })
            .collect(),
        extra: ExtraColumns {
            names: vec!["speed_deg_s".into()],
            values: vec![(0..arm_rows).map(|_| "9".into()).collect()],
        },
    };
    let mut meta = TrialMeta::new(substance, "pp");
    meta.fill_g = Some(150.0);
    meta.day = Some(2);
    meta.iteration = Some(rows as u32 % 7);
    meta.target_g = Some(0.1 + 0.2);
    meta.stop_s = Some(rng.next() * 20.0);
    meta.final_g = Some(rng.next() * 150.0);
    meta.split = Some("train".into());
    meta.extra.insert("operator".into(), json!("xh"));
    meta.extra.insert(
        "scale".into(),
        json!({"model": "HX711", "rate_hz": 10, "offset_g": -0.30000000000000004, "ok": true}),
    );
    meta.extra
        .insert("tags".into(), json!(["a", 1, null, 2.5e-10]));
    Trial {
        id: id.into(),
        meta,
        capacitance,
        weight: Some(weight),
        arm: Some(arm),
    }
}

fn pour_dataset() -> Dataset {
    let mut rng = Rng(0x2545_F491_4F6C_DD1D);
    let mut info = DatasetInfo::new(TrialKind::Pour);
    info.extra.insert("electrodes".into(), json!(10));
    info.extra
        .insert("capacitance_rate_hz".into(), json!(100.0));
    info.extra
        .insert("description".into(), json!("synthetic pours; ünïcödé ok"));
    let trials = vec![
        pour_trial("oil-00", "oil", 50, &mut rng),
        pour_trial("oil-01", "oil", 7, &mut rng),
        pour_trial("water-00", "water", 120, &mut rng),
    ];
    Dataset {
        root: PathBuf::new(),
        info,
        trials,
    }
}

/// Grasps: no scale; one trial with an arm file that has no phase column, one with nothing
/// optional, and a meta with only the required keys.
fn grasp_dataset() -> Dataset {
    let mut rng = Rng(7);
    let trial = |id: &str, substance: &str, rows: usize, rng: &mut Rng| {
        let t_s: Vec<f64> = (0..rows).map(|i| 1000.0 + i as f64 / 100.0).collect();
        let counts = (0..rows)
            .map(|_| {
                std::array::from_fn(|e| (e as f64 * 100.0 + (3.0 * rng.next()).floor()) as f32)
            })
            .collect();
        Trial {
            id: id.into(),
            meta: TrialMeta::new(substance, "glass"),
            capacitance: Capacitance::new(t_s, counts),
            weight: None,
            arm: None,
        }
    };
    let mut a = trial("g-rice-1", "rice", 30, &mut rng);
    a.arm = Some(ArmSeries {
        t_s: vec![0.5, 1.5],
        angle_deg: vec![-0.1 - 0.2, 0.0],
        phase: vec![None, None],
        extra: ExtraColumns::default(),
    });
    a.meta.day = Some(0);
    a.meta.extra.insert("grip_n".into(), json!(12.75));
    let b = trial("g-water-1", "water", 1, &mut rng);
    let mut info = DatasetInfo::new(TrialKind::Grasp);
    info.extra
        .insert("objects".into(), json!({"glass": "250 ml"}));
    Dataset {
        root: PathBuf::new(),
        info,
        trials: vec![a, b],
    }
}

/// `ds` as loaded from `root` (the root is part of the struct).
fn at(mut ds: Dataset, root: &Path) -> Dataset {
    ds.root = root.to_path_buf();
    ds
}

#[test]
fn pour_dataset_round_trips_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = pour_dataset();
    ds.write(tmp.path()).unwrap();
    let back = Dataset::load(tmp.path()).unwrap();
    assert_eq!(back, at(ds.clone(), tmp.path()));

    // Writing what was read gives the same bytes (a stable layout, not just equal values).
    let tmp2 = tempfile::tempdir().unwrap();
    back.write(tmp2.path()).unwrap();
    for rel in [
        "dataset.json",
        "trials/oil-00/meta.json",
        "trials/oil-00/capacitance.csv",
        "trials/oil-00/weight.csv",
        "trials/oil-00/arm.csv",
    ] {
        assert_eq!(
            std::fs::read(tmp.path().join(rel)).unwrap(),
            std::fs::read(tmp2.path().join(rel)).unwrap(),
            "{rel}"
        );
    }
}

#[test]
fn written_files_look_as_documented() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = pour_dataset();
    ds.write(tmp.path()).unwrap();
    let info = std::fs::read_to_string(tmp.path().join("dataset.json")).unwrap();
    assert!(
        info.starts_with(&format!(
            "{{\n  \"format\": \"{FORMAT}\",\n  \"kind\": \"pour\",\n"
        )),
        "{info}"
    );
    let trial = tmp.path().join("trials/oil-00");
    let cap = std::fs::read_to_string(trial.join("capacitance.csv")).unwrap();
    let mut lines = cap.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,e0,e1,e2,e3,e4,e5,e6,e7,e8,e9,board_temp_c,note"
    );
    // Integral counts print without a fraction; 0.1 + 0.2 prints in full.
    let first = lines.next().unwrap();
    assert!(
        first.starts_with("0.30000000000000004,") && first.contains(",601,602,"),
        "{first}"
    );
    let meta = std::fs::read_to_string(trial.join("meta.json")).unwrap();
    let keys: Vec<&str> = meta
        .lines()
        .filter(|l| l.starts_with("  \""))
        .map(|l| l.trim().split('"').nth(1).unwrap())
        .collect();
    assert_eq!(
        keys[..9],
        [
            "substance",
            "container",
            "fill_g",
            "day",
            "iteration",
            "target_g",
            "stop_s",
            "final_g",
            "split"
        ]
    );
    assert_eq!(keys.len(), 12);
    let arm = std::fs::read_to_string(trial.join("arm.csv")).unwrap();
    assert!(
        arm.starts_with("t_s,angle_deg,phase,speed_deg_s\n0.1,0,forward,9\n"),
        "{arm}"
    );
}

#[test]
fn grasp_dataset_round_trips_through_the_streaming_writer() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("grasps");
    let ds = grasp_dataset();
    let mut writer = DatasetWriter::create(&root, &ds.info).unwrap();
    writer.write_trial(&ds.trials[0]).unwrap();
    drop(writer);
    let mut writer = DatasetWriter::open_existing(&root).unwrap();
    writer.write_trial(&ds.trials[1]).unwrap();

    let back = Dataset::load(&root).unwrap();
    assert_eq!(back, at(ds.clone(), &root));
    assert!(!root.join("trials/g-rice-1/weight.csv").exists());
    let arm = std::fs::read_to_string(root.join("trials/g-rice-1/arm.csv")).unwrap();
    assert_eq!(arm, "t_s,angle_deg\n0.5,-0.30000000000000004\n1.5,0\n");
    assert_eq!(back.substances(), ["rice", "water"]);
    assert_eq!(back.trials[1].duration_s(), 0.0);
}

/// Where the real dataset is: `$ROBOCAP_REAL_DATA`, else `../shared/data/robocap-pours-2023`
/// next to the crate. `None` (skip) if neither exists, unless running under CI.
fn real_data() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ROBOCAP_REAL_DATA") {
        let path = PathBuf::from(path);
        assert!(
            path.join("dataset.json").is_file(),
            "ROBOCAP_REAL_DATA={} has no dataset.json",
            path.display()
        );
        return Some(path);
    }
    let fallback = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/robocap-pours-2023");
    if fallback.join("dataset.json").is_file() {
        return Some(fallback);
    }
    let message = format!(
        "real dataset not found: set ROBOCAP_REAL_DATA to the robocap-pours-2023 directory \
         (also looked in {})",
        fallback.display()
    );
    if std::env::var_os("CI").is_some() {
        panic!("{message}");
    }
    eprintln!("SKIPPED real_dataset_loads_and_round_trips: {message}");
    None
}

#[test]
fn real_dataset_loads_and_round_trips() {
    let Some(root) = real_data() else { return };
    let start = Instant::now();
    let ds = Dataset::load(&root).unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "loaded {} trials from {} in {:.0?}",
        ds.trials.len(),
        root.display(),
        start.elapsed()
    );

    assert_eq!(ds.info.kind, TrialKind::Pour);
    for key in ["electrodes", "electrode_order", "source", "description"] {
        assert!(
            ds.info.extra.contains_key(key),
            "dataset.json key {key} lost"
        );
    }
    assert_eq!(ds.info.extra["electrodes"], json!(ELECTRODES));

    assert_eq!(ds.trials.len(), 40);
    let substances = ds.substances();
    assert_eq!(substances.len(), 5, "{substances:?}");
    for s in &substances {
        let n = ds.trials.iter().filter(|t| &t.meta.substance == s).count();
        assert_eq!(n, 8, "{s}");
    }
    for t in &ds.trials {
        let c = &t.capacitance;
        assert!(c.len() >= 1900, "{}: {} samples", t.id, c.len());
        assert_eq!(c.counts.len(), c.len());
        assert_eq!(c.counts[0].len(), 10);
        assert!(c.extra.is_empty(), "{}", t.id);
        let w = t
            .weight
            .as_ref()
            .unwrap_or_else(|| panic!("{}: no weight", t.id));
        assert!(w.len() >= 1900, "{}", t.id);
        assert_eq!(t.meta.fill_g, Some(150.0));
        assert!((t.duration_s() - 19.99).abs() < 0.05, "{}", t.id);
        // Weight at the end of the pour: most of the 150 g arrived.
        let end = t.weight_at(t.duration_s()).unwrap();
        assert!(end > 100.0 && end < 160.0, "{}: {end} g", t.id);
    }

    let tmp = tempfile::tempdir().unwrap();
    ds.write(tmp.path()).unwrap();
    let back = Dataset::load(tmp.path()).unwrap();
    assert_eq!(back.info, ds.info);
    assert_eq!(back.trials, ds.trials);
}
