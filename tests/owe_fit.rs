//! The overpour (OWE) fit: the fit itself on synthetic pours, the collection of uncorrected
//! pours on the virtual rig, and `robocap-train owe` on what was collected.

use robocap::dataset::{Capacitance, Dataset, Trial, TrialMeta};
use robocap::eval::owe_collect::{collect_owe, CollectMode, Collected, OweCollectConfig};
use robocap::pwp::PwpModel;
use robocap::rig::VIRTUAL_RIG_MODEL;
use robocap::sim::Substance;
use robocap::stop::owe::load_for;
use robocap::train::owe::{fit_owe, write_calibration, FlowUnavailable, OweFitError, OweModel};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A pour that rotated back at estimate `x` and ended at `final_g` on the scale.
fn pour(id: &str, substance: &str, x: f64, final_g: Option<f64>, outcome: &str) -> Trial {
    let mut meta = TrialMeta::new(substance, "pp");
    meta.final_g = final_g;
    meta.extra.insert("estimate_at_stop_g".into(), json!(x));
    meta.extra.insert("stop_weight_g".into(), json!(x));
    meta.extra.insert("outcome".into(), json!(outcome));
    Trial {
        id: id.into(),
        meta,
        capacitance: Capacitance::new(vec![0.0], vec![[100.0; 10]]),
        weight: None,
        arm: None,
    }
}

#[test]
fn fit_recovers_a_known_quadratic_and_reports_skips() {
    let truth = [4.0, 0.3, -0.002];
    let over = |x: f64| truth[0] + truth[1] * x + truth[2] * x * x;
    let mut trials = Vec::new();
    for (i, x) in (30..=110).step_by(10).enumerate() {
        let x = f64::from(x) + 0.3 * i as f64;
        trials.push(pour(
            &format!("w{i}"),
            "water",
            x,
            Some(x + over(x)),
            "done",
        ));
    }
    // Another substance (ignored), an aborted pour, one without final_g, one without the
    // estimate, one whose rotate-back came before the stop weight: skipped, with reasons.
    trials.push(pour("r0", "rice", 50.0, Some(10.0), "done"));
    trials.push(pour("bad-aborted", "water", 60.0, Some(0.0), "aborted"));
    trials.push(pour("bad-final", "water", 60.0, None, "done"));
    let mut no_x = pour("bad-x", "water", 60.0, Some(80.0), "done");
    no_x.meta.extra.remove("estimate_at_stop_g");
    trials.push(no_x);
    let mut early = pour("bad-early", "water", 60.0, Some(70.0), "done");
    early.meta.extra.insert("stop_weight_g".into(), json!(90.0));
    trials.push(early);

    let refs: Vec<&Trial> = trials.iter().collect();
    let fit = fit_owe(&refs, "water", "synthetic").unwrap();
    let c = &fit.calibration;
    for (got, want) in [c.c0, c.c1, c.c2].into_iter().zip(truth) {
        assert!((got - want).abs() < 1e-9, "{c:?}");
    }
    assert_eq!(fit.stats.n, 9);
    assert!(
        fit.stats.rmse_g < 1e-9 && fit.stats.loo_rmse_g < 1e-9,
        "{:?}",
        fit.stats
    );
    let [lo, hi] = c.fit_range_g.unwrap();
    assert_eq!((lo, hi), (30.0, 110.0 + 0.3 * 8.0));
    let skipped: Vec<&str> = fit.skipped.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(skipped, ["bad-aborted", "bad-final", "bad-x", "bad-early"]);
    let reasons: Vec<String> = fit.skipped.iter().map(|s| s.reason.to_string()).collect();
    assert!(reasons[0].contains("aborted"), "{reasons:?}");
    assert!(reasons[1].contains("final_g"), "{reasons:?}");
    assert!(reasons[2].contains("estimate_at_stop_g"), "{reasons:?}");
    assert!(
        reasons[3].contains("short of the stop weight"),
        "{reasons:?}"
    );

    // The statistics travel in the calibration's [fit] table.
    let t = c.extra["fit"].as_table().unwrap();
    assert_eq!(t["pours"].as_integer(), Some(9));
    assert_eq!(t["skipped"].as_integer(), Some(4));
    assert_eq!(t["dataset"].as_str(), Some("synthetic"));
    assert!(t.contains_key("loo_rmse_g") && t.contains_key("rmse_g"));
    assert!(c.source.contains("synthetic"));
}

/// [`pour`] with the controller's flow at the stop recorded.
fn pour_at_flow(id: &str, substance: &str, x: f64, r: f64, final_g: f64) -> Trial {
    let mut t = pour(id, substance, x, Some(final_g), "done");
    t.meta.extra.insert("flow_at_stop_g_s".into(), json!(r));
    t
}

#[test]
fn an_overpour_that_is_the_flow_chooses_the_flow_model_and_recovers_it() {
    // overpour = 2 + 0.35 r exactly, r varying on its own between the pours.
    let trials: Vec<Trial> = (0..12)
        .map(|i| {
            let x = 30.0 + 8.0 * f64::from(i);
            let r = 40.0 + 30.0 * f64::from((i * 5) % 7) / 6.0;
            pour_at_flow(&format!("p{i}"), "rice", x, r, x + 2.0 + 0.35 * r)
        })
        .collect();
    let refs: Vec<&Trial> = trials.iter().collect();
    let fit = fit_owe(&refs, "rice", "synthetic").unwrap();
    assert_eq!(fit.stats.model, OweModel::Flow, "{:?}", fit.stats);
    let c = &fit.calibration;
    for (got, want) in [c.c0, c.c1, c.c2, c.c3]
        .into_iter()
        .zip([2.0, 0.0, 0.0, 0.35])
    {
        assert!((got - want).abs() < 1e-7, "{c:?}");
    }
    assert!(fit.stats.flow_loo_rmse_g.unwrap() < 1e-6);
    assert!(fit.stats.quadratic_loo_rmse_g > 1.0, "{:?}", fit.stats);
    let rs: Vec<f64> = (0..12)
        .map(|i| 40.0 + 30.0 * f64::from((i * 5) % 7) / 6.0)
        .collect();
    let mean = rs.iter().sum::<f64>() / 12.0;
    assert!((c.flow_ref_g_s.unwrap() - mean).abs() < 1e-9);
    assert_eq!(c.flow_range_g_s, Some([40.0, 70.0]));
    let t = c.extra["fit"].as_table().unwrap();
    assert_eq!(t["model"].as_str(), Some("flow"));
    assert!(t.contains_key("quadratic_loo_rmse_g") && t.contains_key("flow_loo_rmse_g"));
    // Written as robocap-owe/2, and it loads back.
    let dir = tempfile::tempdir().unwrap();
    let path = write_calibration(&fit, dir.path(), "a test").unwrap();
    assert!(std::fs::read_to_string(&path)
        .unwrap()
        .contains("format = \"robocap-owe/2\""));
    let back = load_for(dir.path(), "rice").unwrap();
    assert_eq!((back.c3, back.flow_ref_g_s), (c.c3, c.flow_ref_g_s));
}

#[test]
fn a_quadratic_overpour_with_noise_keeps_the_quadratic() {
    // overpour = 4 + 0.3 x - 0.002 x^2 +- 1 g, the flow unrelated to it.
    let trials: Vec<Trial> = (0..16)
        .map(|i| {
            let x = 30.0 + 6.0 * f64::from(i);
            let r = 45.0 + 20.0 * f64::from((i * 3) % 5) / 4.0;
            let noise = if (i * 7) % 3 == 0 { 1.0 } else { -0.5 };
            let y = 4.0 + 0.3 * x - 0.002 * x * x + noise;
            pour_at_flow(&format!("q{i}"), "water", x, r, x + y)
        })
        .collect();
    let refs: Vec<&Trial> = trials.iter().collect();
    let fit = fit_owe(&refs, "water", "synthetic").unwrap();
    assert_eq!(fit.stats.model, OweModel::Quadratic, "{:?}", fit.stats);
    let (quad, flow) = (
        fit.stats.quadratic_loo_rmse_g,
        fit.stats.flow_loo_rmse_g.unwrap(),
    );
    assert!(flow >= quad, "{quad} {flow}");
    assert_eq!(fit.calibration.c3, 0.0);
    assert_eq!(fit.calibration.flow_ref_g_s, None);
    assert_eq!(fit.calibration.written_format(), "robocap-owe/1");
    assert_eq!(
        fit.calibration.extra["fit"]["model"].as_str(),
        Some("quadratic")
    );

    // One pour without a recorded flow: no flow model, and the fit says why.
    let mut old = trials.clone();
    old[3].meta.extra.remove("flow_at_stop_g_s");
    let refs: Vec<&Trial> = old.iter().collect();
    let fit = fit_owe(&refs, "water", "synthetic").unwrap();
    assert_eq!(fit.stats.model, OweModel::Quadratic);
    assert_eq!(fit.stats.flow_loo_rmse_g, None);
    assert_eq!(
        fit.comparison.flow,
        Err(FlowUnavailable::MissingFlow {
            missing: 1,
            pours: 16
        })
    );
    let why = fit.calibration.extra["fit"]["flow_unavailable"]
        .as_str()
        .unwrap();
    assert!(why.contains("flow_at_stop_g_s"), "{why}");
    // Five pours with flows are too few for the flow model.
    let refs: Vec<&Trial> = trials.iter().take(5).collect();
    let fit = fit_owe(&refs, "water", "synthetic").unwrap();
    assert_eq!(
        fit.comparison.flow,
        Err(FlowUnavailable::TooFewPours { pours: 5 })
    );
}

#[test]
fn noise_shows_in_the_leave_one_out_error() {
    // Alternating +-1 g around a line: in-sample rmse below 1 g, leave-one-out above it.
    let trials: Vec<Trial> = (0..12)
        .map(|i| {
            let x = 30.0 + 7.0 * f64::from(i);
            let y = 5.0 + 0.1 * x + if i % 2 == 0 { 1.0 } else { -1.0 };
            pour(&format!("p{i}"), "oil", x, Some(x + y), "done")
        })
        .collect();
    let refs: Vec<&Trial> = trials.iter().collect();
    let s = fit_owe(&refs, "oil", "noisy").unwrap().stats;
    assert!(s.rmse_g > 0.5 && s.rmse_g <= 1.0, "{s:?}");
    assert!(s.loo_rmse_g > s.rmse_g, "{s:?}");
    assert!(s.max_abs_residual_g >= s.rmse_g && s.loo_max_abs_residual_g >= s.loo_rmse_g);
}

#[test]
fn pours_of_two_setups_do_not_make_one_calibration() {
    let setup = |back: f64| {
        json!({"pwp_sha256": "ab".repeat(32), "forward_deg_s": 9.0, "back_deg_s": back,
               "command_duration_s": 0.1})
    };
    let trials: Vec<Trial> = (0..8)
        .map(|i| {
            let x = 30.0 + 10.0 * i as f64;
            let mut t = pour(&format!("p{i}"), "water", x, Some(x + 20.0), "done");
            t.meta.fill_g = Some(150.0);
            let back = if i == 5 { 20.0 } else { 30.0 };
            t.meta.extra.insert("setup".into(), setup(back));
            t
        })
        .collect();
    let refs: Vec<&Trial> = trials.iter().collect();
    let e = fit_owe(&refs, "water", "lab").unwrap_err();
    assert!(matches!(e, OweFitError::MixedSetups { .. }), "{e}");
    let text = e.to_string();
    assert!(text.contains("p5") && text.contains("back 20"), "{text}");
    // One setup: it becomes the provenance.
    let refs: Vec<&Trial> = trials.iter().filter(|t| t.id != "p5").collect();
    let fit = fit_owe(&refs, "water", "lab").unwrap();
    let p = fit.calibration.provenance.unwrap();
    assert_eq!(p.back_deg_s, Some(30.0));
    assert_eq!(p.fill_g, Some([150.0, 150.0]));
    assert_eq!(p.dataset.as_deref(), Some("lab"));
}

#[test]
fn too_few_pours_is_a_clear_error() {
    let trials = [
        pour("a", "vinegar", 40.0, Some(50.0), "done"),
        pour("b", "vinegar", 60.0, Some(72.0), "done"),
        pour("c", "vinegar", 80.0, Some(10.0), "aborted"),
    ];
    let refs: Vec<&Trial> = trials.iter().collect();
    let e = fit_owe(&refs, "vinegar", "data/lab").unwrap_err();
    assert!(matches!(e, OweFitError::TooFew { usable: 2, .. }), "{e:?}");
    let msg = e.to_string();
    for part in [
        "data/lab",
        "vinegar",
        "2 usable",
        "at least 3",
        "c: outcome",
    ] {
        assert!(msg.contains(part), "`{part}` not in: {msg}");
    }
    let msg = fit_owe(&refs, "honey", "data/lab").unwrap_err().to_string();
    assert!(
        msg.contains("honey") && msg.contains("no pour of it"),
        "{msg}"
    );
}

/// Stands for the sha256 of the collection's PWP (what `robocap collect-owe` records).
const VIRTUAL_RIG_SHA: &str = "dae9a3845934cfb9293898e0f44cd51373162a78794acd865dc3b3d7048aa873";

/// Four uncorrected water pours on the virtual rig (stops 40 and 70 g, two repeats), plus one
/// appended, collected once for the tests below.
fn collected() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("owe_fit");
        let _ = std::fs::remove_dir_all(&dir);
        let model =
            PwpModel::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(VIRTUAL_RIG_MODEL)).unwrap();
        let mut cfg = OweCollectConfig::new(vec![Substance::Water], vec![40.0, 70.0], 2, 7);
        cfg.pwp_sha256 = Some(VIRTUAL_RIG_SHA.into());
        let mut seen = Vec::new();
        let summary = collect_owe(&model, &cfg, &dir, CollectMode::New, |i, c| {
            if let Collected::Poured { pour, .. } = c {
                seen.push((i, pour.id.clone()))
            }
        })
        .unwrap();
        assert_eq!((summary.written, summary.done), (4, 4), "{summary:?}");
        assert!(summary.all_done());
        let ids: Vec<&str> = seen.iter().map(|(_, id)| id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "owe-water-s040-r1",
                "owe-water-s040-r2",
                "owe-water-s070-r1",
                "owe-water-s070-r2"
            ]
        );
        assert_eq!(seen.last().unwrap().0, 3);
        // A second collection into the same folder needs --append ...
        assert!(collect_owe(&model, &cfg, &dir, CollectMode::New, |_, _| {}).is_err());
        // ... and continues the repeat numbers.
        let mut one = OweCollectConfig::new(vec![Substance::Water], vec![40.0], 1, 7);
        one.pwp_sha256 = cfg.pwp_sha256.clone();
        let mut appended = Vec::new();
        collect_owe(&model, &one, &dir, CollectMode::Append, |_, c| {
            if let Collected::Poured { pour, .. } = c {
                appended.push(pour.id.clone())
            }
        })
        .unwrap();
        assert_eq!(appended, ["owe-water-s040-r3"]);
        dir
    })
}

#[test]
fn collected_pours_form_a_dataset_with_the_fit_inputs() {
    let ds = Dataset::load(collected()).unwrap();
    assert_eq!(ds.trials.len(), 5);
    let mut seeds = Vec::new();
    for t in &ds.trials {
        let m = &t.meta;
        assert_eq!(m.substance, "water");
        assert_eq!(m.extra["outcome"], "done", "{}", t.id);
        let x = m.extra["estimate_at_stop_g"].as_f64().unwrap();
        let stop = m.extra["stop_weight_g"].as_f64().unwrap();
        // The controller's flow at the stop is recorded beside the estimate.
        let r = m.extra["flow_at_stop_g_s"].as_f64().unwrap();
        assert!(r > 1.0 && r < 500.0, "{}: flow {r}", t.id);
        assert!(x >= stop && x < stop + 3.0, "{}: x {x}, stop {stop}", t.id);
        let final_g = m.final_g.unwrap();
        let true_g = m.extra["true_g"].as_f64().unwrap();
        // The scale ends near the truth; neither is the estimate.
        assert!(
            (final_g - true_g).abs() < 5.0,
            "{}: {final_g} vs {true_g}",
            t.id
        );
        assert!(final_g > 0.0 && final_g < 150.0);
        assert!(t.weight.is_some() && !t.capacitance.t_s.is_empty());
        seeds.push(m.extra["owe_collect"]["world_seed"].as_u64().unwrap());
    }
    seeds.sort_unstable();
    seeds.dedup();
    assert_eq!(seeds.len(), 5, "every pour has its own simulator seed");
    assert_eq!(ds.info.extra["generator"]["command"], "robocap collect-owe");
}

#[test]
fn robocap_train_owe_writes_a_loadable_calibration() {
    let data = collected();
    let out = data.with_file_name(format!(
        "{}-cal",
        data.file_name().unwrap().to_string_lossy()
    ));
    let _ = std::fs::remove_dir_all(&out);
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_robocap-train"))
        .args(["owe", "--dataset"])
        .arg(data)
        .arg("--out-dir")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("loo_rmse") && stdout.contains("water"),
        "{stdout}"
    );
    // Five pours: too few for the flow model, and the tool says so.
    assert!(
        stdout.contains("water: no flow model") && stdout.contains("at least 6"),
        "{stdout}"
    );
    let cal = load_for(&out, "water").unwrap();
    assert_eq!(cal.extra["fit"]["pours"].as_integer(), Some(5));
    // What the pours were made with, and the dataset by name, not by path.
    let p = cal
        .provenance
        .as_ref()
        .expect("a fitted calibration says what it is for");
    assert_eq!(p.controller, "robocap");
    assert_eq!(p.pwp_sha256.as_deref(), Some(VIRTUAL_RIG_SHA));
    assert_eq!((p.forward_deg_s, p.back_deg_s), (Some(9.0), Some(30.0)));
    assert_eq!(p.container.as_deref(), Some("pp"));
    assert_eq!(p.fill_g, Some([150.0, 150.0]));
    assert_eq!(p.rig.as_deref(), Some("robocap virtual rig"));
    assert_eq!(p.dataset.as_deref(), Some("owe_fit"));
    let text = std::fs::read_to_string(out.join("owe-water.toml")).unwrap();
    assert!(
        !text.contains(&data.display().to_string()),
        "no machine path in the file:\n{text}"
    );
    let [lo, hi] = cal.fit_range_g.unwrap();
    assert!(lo >= 40.0 && hi < 73.0, "{lo}..{hi}");
    // The polynomial follows the pours it was fitted on.
    for t in &Dataset::load(data).unwrap().trials {
        let x = t.meta.extra["estimate_at_stop_g"].as_f64().unwrap();
        let y = t.meta.final_g.unwrap() - x;
        assert!(
            (cal.overpour_g(x) - y).abs() < 5.0,
            "{}: {y} vs {cal:?}",
            t.id
        );
    }
    assert!(out.join("owe-water.png").exists());

    // A substance the dataset lacks: a clear error, and no file.
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_robocap-train"))
        .args(["owe", "--substance", "rice", "--dataset"])
        .arg(data)
        .arg("--out-dir")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("rice") && stderr.contains("at least 3"),
        "{stderr}"
    );
    assert!(!out.join("owe-rice.toml").exists());
}
