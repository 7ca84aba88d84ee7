//! `robocap eval-replay` on the authors' real pours (skipped when the data is not there, except
//! under CI): a short run through the binary, the replay's stop moment against `robocap
//! predict --stride 0.01`'s crossing of the stop weight, the measured/modelled split, and a
//! target no recording can reach.

use robocap::dataset::{Dataset, Trial};
use robocap::eval::choose_model;
use robocap::eval::replay::{
    evaluate_replay, replay_control_config, ReplayCalibration, ReplayConfig, ReplayRow, CSV_HEADER,
};
use robocap::feed::replay::{replay_stop, StopKind, TiltProfile, WristAngle};
use robocap::predict::{batch_predictor, predict_trial};
use robocap::pwp::{PwpCard, PwpModel, PwpPredictor};
use robocap::stop::{owe, owe_controller};
use robocap::train::owe::{compare_models, FitPoint, OweModel};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `$ROBOCAP_REAL_DATA`, else `../shared/data/robocap-pours-2023` next to the crate; `None`
/// (skip) when neither exists, unless under CI.
fn real_data() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ROBOCAP_REAL_DATA") {
        return Some(PathBuf::from(path));
    }
    let fallback = manifest().join("../shared/data/robocap-pours-2023");
    if fallback.join("dataset.json").is_file() {
        return Some(fallback);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "real dataset not found: set ROBOCAP_REAL_DATA"
    );
    eprintln!("SKIPPED: real dataset not found");
    None
}

/// The cross-validation folds, loaded once.
fn folds() -> &'static [PwpModel] {
    static MODELS: OnceLock<Vec<PwpModel>> = OnceLock::new();
    MODELS.get_or_init(|| {
        (0..4)
            .map(|k| {
                let p = manifest().join(format!("models/pwp-cv/fold-{k}.safetensors"));
                PwpModel::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            })
            .collect()
    })
}

/// The real dataset cut to `ids`, in that order.
fn subset(root: &Path, ids: &[&str]) -> Dataset {
    let mut d = Dataset::load(root).expect("the real dataset loads");
    d.trials.retain(|t| ids.contains(&t.id.as_str()));
    d.trials
        .sort_by_key(|t| ids.iter().position(|id| *id == t.id));
    assert_eq!(d.trials.len(), ids.len());
    d
}

fn calibration() -> ReplayCalibration {
    ReplayCalibration::Files(manifest().join("calibration"))
}

#[test]
fn a_short_run_through_the_binary_writes_the_table_the_csv_the_json_and_a_plot() {
    let Some(root) = real_data() else { return };
    let out = tempfile::tempdir().unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .current_dir(manifest())
        .args(["eval-replay", "--dataset"])
        .arg(&root)
        .args([
            "--model",
            "models/pwp-cv",
            "--targets",
            "100",
            "--limit",
            "2",
        ])
        .args(["--threads", "2", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("measured") && stdout.contains("modelled"),
        "{stdout}"
    );
    let overall = stdout
        .lines()
        .find(|l| l.starts_with("overall") && l.contains(" all "))
        .unwrap_or_else(|| panic!("no overall line: {stdout}"));
    assert!(
        overall.contains("2/2") && overall.ends_with("3.2"),
        "{overall}"
    );

    let csv = std::fs::read_to_string(out.path().join("replay.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], CSV_HEADER);
    assert_eq!(lines.len(), 3, "{csv}");
    // Every row has a cell per column (no quoted commas in these rows), the calibration's
    // model among them.
    let columns: Vec<&str> = CSV_HEADER.split(',').collect();
    let model = columns.iter().position(|c| *c == "owe_model").unwrap();
    for line in &lines[1..] {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), columns.len(), "{line}");
        assert_eq!(cells[model], "quadratic", "{line}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(json["format"], "robocap-eval-replay/1");
    assert_eq!(json["paper_mean_abs_error_g"], 3.2);
    let last = json["groups"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(last["substance"], "overall");
    assert_eq!(last["counted"], 2);
    // The dataset's first two pours are lentils: one plot.
    let png = std::fs::read(out.path().join("plots/lentils.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
}

/// The first row whose `w_hat_g` reaches `stop_g`, as the time of that window's newest
/// sample (the tick that runs a window runs at its last sample).
fn predicted_crossing_s(model: &PwpModel, trial: &Trial, stop_g: f64) -> Option<f64> {
    let mut pred = batch_predictor(model.clone());
    let rows = predict_trial(&mut pred, trial, 1).unwrap();
    let window = model.card.window_samples;
    let k = rows.iter().position(|r| r.w_hat_g >= stop_g)?;
    Some(trial.capacitance.t_s[k + window - 1])
}

#[test]
fn the_replayed_stop_is_where_predict_at_10_ms_crosses_the_stop_weight() {
    let Some(root) = real_data() else { return };
    let data = subset(&root, &["water-03", "rice-05", "oil-06"]);
    let cards: Vec<&PwpCard> = folds().iter().map(|m| &m.card).collect();
    let mut compared = 0;
    for trial in &data.trials {
        let choice = choose_model(&cards, trial).unwrap();
        assert!(!choice.in_sample, "{}", trial.id);
        let model = &folds()[choice.model];
        let row = model.card.substance_row(&trial.meta.substance).unwrap();
        let cal = owe::load_for(&manifest().join("calibration"), &trial.meta.substance).unwrap();
        for target in [50.0, 100.0] {
            let plan = cal.plan(target).unwrap();
            let controller = owe_controller(
                replay_control_config(),
                plan,
                PwpPredictor::new(model.clone(), 1),
                row,
            )
            .unwrap();
            let angle = WristAngle::of(trial, TiltProfile::default());
            let replay = replay_stop(controller, trial, &angle);
            assert_eq!(replay.kind, StopKind::StopWeight, "{} {target}", trial.id);
            let stop_s = replay.stop_s.unwrap();
            let crossing = predicted_crossing_s(model, trial, plan.stop_weight_g).unwrap();
            assert!(
                (stop_s - crossing).abs() <= 0.01 + 1e-9,
                "{} at {target} g: replay stops at {stop_s} s, predict crosses {} g at {crossing} s",
                trial.id,
                plan.stop_weight_g
            );
            compared += 1;
        }
    }
    assert_eq!(compared, 6);
}

#[test]
fn measured_plus_modelled_is_the_final_weight_and_an_unreachable_target_is_named() {
    let Some(root) = real_data() else { return };
    let data = subset(&root, &["vinegar-02", "water-05"]);
    let cfg = ReplayConfig {
        targets_g: vec![75.0, 160.0],
        threads: 2,
        ..ReplayConfig::default()
    };
    let bar = indicatif::ProgressBar::hidden();
    let ev = evaluate_replay(folds(), &data, &calibration(), &cfg, &bar).unwrap();
    assert_eq!(ev.rows.len(), 4);
    for r in ev.rows.iter().filter(|r| r.target_g == 160.0) {
        // 150 g fills: no recording reaches 160 g (nor has the calibration a stop weight).
        assert!(!r.reachable && !r.counted, "{r:?}");
        assert_eq!(r.status, "not reachable");
        assert!(r.facts.total_g < 160.0 + cfg.headroom_g);
    }
    for r in ev.rows.iter().filter(|r| r.target_g == 75.0) {
        assert!(r.reachable && r.counted && r.status.is_empty(), "{r:?}");
        let o = r.outcome.as_ref().expect("every pour stops");
        assert!(
            (o.w_at_stop_g + o.in_flight_g - o.measured_g).abs() < 1e-9,
            "{r:?}"
        );
        assert!(
            (o.measured_g + o.modelled_g - o.final_g).abs() < 1e-9,
            "{r:?}"
        );
        assert!((r.error_g.unwrap() - (o.final_g - r.target_g)).abs() < 1e-9);
        assert!(o.modelled_g >= 0.0 && o.modelled_g <= o.modelled_uncapped_g + 1e-12);
        assert!(
            o.final_g <= r.facts.total_g + 1e-9,
            "no more than the cup held: {r:?}"
        );
        // The measured part is the recording itself, W(t_stop + d) less the tare.
        let trial = data.trial(&r.id).unwrap();
        let stop_s = r.stop_s.unwrap();
        let w = trial.weight_at(stop_s + cfg.fall_delay_s).unwrap() - r.facts.tare_g;
        assert!((o.measured_g - w).abs() < 1e-9);
        let tracking = r.estimate_at_stop_g.unwrap() - o.measured_g;
        assert!((o.tracking_error_g - tracking).abs() < 1e-9);
        assert!(o.modelled_g > 0.0 && o.back_s > 0.0, "{r:?}");
    }
    let groups = robocap::eval::replay::summarize(&ev.rows);
    let unreachable = groups
        .iter()
        .find(|g| g.substance == "overall" && g.target_g == Some(160.0))
        .unwrap();
    assert_eq!((unreachable.counted, unreachable.not_reachable), (0, 2));
    assert_eq!(unreachable.mean_abs_error_g, None, "not averaged in");
    let overall = groups.last().unwrap();
    assert_eq!((overall.counted, overall.not_reachable), (2, 2));
    let csv = robocap::eval::replay::results_csv(&ev.rows);
    assert_eq!(csv.matches(",not reachable\n").count(), 2, "{csv}");
}

#[test]
fn a_leave_one_pour_out_calibration_never_stops_a_pour_with_a_fit_that_saw_it() {
    let Some(root) = real_data() else { return };
    // Every water pour (with seven others the flow model can be tried), three of rice (too
    // few for it).
    let ids = [
        "water-00", "water-01", "water-02", "water-03", "water-04", "water-05", "water-06",
        "water-07", "rice-01", "rice-04", "rice-07",
    ];
    let data = subset(&root, &ids);
    let stops = vec![40.0, 55.0, 70.0, 85.0, 100.0, 115.0];
    let bar = indicatif::ProgressBar::hidden();
    // The uncorrected replays by hand: a calibration of zeros stops at the target itself.
    let zeros = tempfile::tempdir().unwrap();
    for s in ["water", "rice"] {
        owe::OweCalibration::new(s, [0.0; 3])
            .save(&zeros.path().join(format!("owe-{s}.toml")))
            .unwrap();
    }
    let uncorrected = evaluate_replay(
        folds(),
        &data,
        &ReplayCalibration::Files(zeros.path().to_owned()),
        &ReplayConfig {
            targets_g: stops.clone(),
            threads: 2,
            ..ReplayConfig::default()
        },
        &bar,
    )
    .unwrap();
    let cfg = ReplayConfig {
        targets_g: vec![90.0],
        threads: 2,
        ..ReplayConfig::default()
    };
    let loo = evaluate_replay(
        folds(),
        &data,
        &ReplayCalibration::LeaveOnePourOut { stops_g: stops },
        &cfg,
        &bar,
    )
    .unwrap();
    assert_eq!(loo.rows.len(), ids.len());
    // (pour, x, what followed, the controller's flow at the stop) of a row.
    let point = |r: &ReplayRow| FitPoint {
        pour: ids.iter().position(|id| *id == r.id).unwrap(),
        x_g: r.estimate_at_stop_g.unwrap(),
        overpour_g: r.outcome.as_ref().unwrap().final_g - r.estimate_at_stop_g.unwrap(),
        flow_g_s: r.flow_at_stop_g_s,
    };
    let mut flow_tried = 0;
    for row in &loo.rows {
        // The fit of the other pours of the substance, made here from the uncorrected rows,
        // the model chosen among those pours alone.
        let others: Vec<FitPoint> = uncorrected
            .rows
            .iter()
            .filter(|r| r.substance == row.substance && r.id != row.id)
            .filter(|r| matches!(r.stop, StopKind::StopWeight))
            .map(point)
            .collect();
        assert!(others.len() >= 6, "{}: {} points", row.id, others.len());
        assert!(others.iter().all(|p| p.flow_g_s.is_some()));
        let cmp = compare_models(&others);
        if row.substance == "water" {
            // Seven other pours, each with its flow: the flow model is fitted and compared.
            assert!(cmp.flow.is_ok(), "{}: {:?}", row.id, cmp.flow);
            flow_tried += 1;
        } else {
            assert!(cmp.flow.is_err(), "two other rice pours are too few");
        }
        let cal = cmp.calibration(&row.substance, &others);
        let plan = cal.plan(90.0).unwrap();
        let got = row.stop_weight_g.expect("a plan");
        assert!(
            (got - plan.stop_weight_g).abs() < 1e-9,
            "{}: {got} vs {plan:?}",
            row.id
        );
        assert_eq!(row.owe_model, Some(cmp.chosen), "{}", row.id);
        // With the pour's own points in the fit, the stop weight would differ: it is left out.
        let all: Vec<FitPoint> = uncorrected
            .rows
            .iter()
            .filter(|r| r.substance == row.substance && matches!(r.stop, StopKind::StopWeight))
            .map(point)
            .collect();
        let with_it = compare_models(&all).calibration(&row.substance, &all);
        assert!(
            (with_it.plan(90.0).unwrap().stop_weight_g - got).abs() > 1e-6,
            "{}",
            row.id
        );
        assert!(row.counted && row.error_g.is_some(), "{row:?}");
        // The flow the row reports is the decision's own.
        if row.stop == StopKind::StopWeight {
            assert!(row.flow_at_stop_g_s.is_some() && row.stop_weight_at_stop_g.is_some());
            if row.owe_model == Some(OweModel::Quadratic) {
                assert_eq!(row.stop_weight_at_stop_g, row.stop_weight_g);
            }
        }
    }
    assert_eq!(flow_tried, 8);
}

#[test]
fn write_calibration_writes_one_loadable_modelled_file_per_substance() {
    let Some(root) = real_data() else { return };
    let out = tempfile::tempdir().unwrap();
    let cal = out.path().join("cal");
    let run = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .current_dir(manifest())
        .args(["eval-replay", "--dataset"])
        .arg(&root)
        .args([
            "--model",
            "models/pwp-cv",
            "--calibration",
            "loo",
            "--owe-stops",
            "40,70,100",
            "--targets",
            "90",
            "--no-plots",
            "--threads",
            "2",
            "--out",
        ])
        .arg(out.path().join("replay"))
        .arg("--write-calibration")
        .arg(&cal)
        .args(["--for-pwp", "models/pwp.safetensors"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let mut files: Vec<String> = std::fs::read_dir(&cal)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "owe-lentils.toml",
            "owe-oil.toml",
            "owe-rice.toml",
            "owe-vinegar.toml",
            "owe-water.toml"
        ]
    );
    for s in ["lentils", "oil", "rice", "vinegar", "water"] {
        let c = owe::load_for(&cal, s).unwrap();
        assert!(
            c.source.contains("MODELLED")
                && c.source.contains("not measured on a rig")
                && c.source.contains("models/pwp-cv/fold-0.safetensors")
                && c.source.contains("sha256")
                && c.source.contains("back_deg_s = 30")
                && c.source.contains("d = 0.2 s"),
            "{s}: {}",
            c.source
        );
        let fit = c.extra["fit"].as_table().unwrap();
        assert_eq!(fit["pours"].as_integer(), Some(8), "{s}");
        assert!(fit.contains_key("quadratic_loo_rmse_g") && fit.contains_key("model"));
        assert_eq!(c.has_flow(), fit["model"].as_str() == Some("flow"), "{s}");
        assert!(c.plan(90.0).is_ok(), "{s}");
        // For the model trained on every pour (the folds stand in for it), this controller's
        // speeds and the recordings' cup and fill; no rig.
        let p = c.provenance.as_ref().unwrap();
        let shipped =
            robocap::stop::provenance::file_sha256(&manifest().join("models/pwp.safetensors"))
                .unwrap();
        assert_eq!(p.pwp_sha256.as_deref(), Some(shipped.as_str()), "{s}");
        assert_eq!((p.forward_deg_s, p.back_deg_s), (Some(9.0), Some(30.0)));
        assert_eq!(p.container.as_deref(), Some("pp"));
        assert_eq!(p.fill_g, Some([150.0, 150.0]));
        assert_eq!((p.rig.as_deref(), p.command_duration_s), (None, None));
    }
    // Without a leave-one-pour-out calibration there is nothing to fit.
    let run = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .current_dir(manifest())
        .args(["eval-replay", "--dataset"])
        .arg(&root)
        .args(["--limit", "1", "--out"])
        .arg(out.path().join("files"))
        .arg("--write-calibration")
        .arg(out.path().join("none"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("--calibration loo"));
}
