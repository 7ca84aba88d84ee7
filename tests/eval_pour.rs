//! `robocap eval-pour` and `robocap::eval::pour_eval`: the closed-loop pour experiment in virtual
//! time. A small grid runs through the real controller and writes its files; the summary agrees
//! with a recomputation from results.csv; the same grid gives the same pours on any number of
//! threads; aborted, unfinished and unset-up pours are counted as failures; the CLI runs.

use robocap::eval::pour_eval::{
    mark_traces, results_csv, run_cases, save_fig8, save_traces, summarize, ControllerFactory,
    GridConfig, PourCase, PourResult, PourStatus, StopReason,
};
use robocap::feed::lockstep::LockstepConfig;
use robocap::rig::{VIRTUAL_RIG_CALIBRATION, VIRTUAL_RIG_MODEL};
use robocap::sim::Substance;
use robocap_controller::ControlConfig;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn project() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn factory(substances: &[Substance], control: ControlConfig) -> ControllerFactory {
    ControllerFactory::load(
        &project().join(VIRTUAL_RIG_MODEL),
        &project().join(VIRTUAL_RIG_CALIBRATION),
        substances,
        control,
    )
    .expect("the virtual rig's PWP and calibration load")
}

fn small_grid() -> GridConfig {
    GridConfig {
        substances: vec![Substance::Water, Substance::Rice],
        targets_g: vec![75.0],
        repeats: 2,
        seed: 7,
        ..GridConfig::default()
    }
}

fn run(
    cases: &[PourCase],
    f: &ControllerFactory,
    cfg: &LockstepConfig,
    threads: usize,
) -> Vec<PourResult> {
    let mut seen = Vec::new();
    let results = run_cases(cases, &|c| f.make(c), cfg, threads, |n, r| {
        seen.push((n, r.case.id()))
    });
    assert_eq!(seen.len(), cases.len(), "on_done is called once per pour");
    assert_eq!(
        seen.iter().map(|s| s.0).collect::<Vec<_>>(),
        (1..=cases.len()).collect::<Vec<_>>()
    );
    results
}

/// results.csv as column name -> cells.
fn read_csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "{l}");
            header
                .iter()
                .zip(cells)
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect()
}

fn num(v: &Value) -> Option<f64> {
    v.as_f64()
}

/// Checks one group of summary.json against the rows of results.csv it covers.
fn check_group(group: &Value, rows: &[&BTreeMap<String, String>], what: &str) {
    let counted: Vec<&&BTreeMap<String, String>> = rows
        .iter()
        .filter(|r| (r["status"] == "done" || r["status"] == "limit") && !r["final_g"].is_empty())
        .collect();
    let f = |r: &BTreeMap<String, String>, c: &str| r[c].parse::<f64>().unwrap();
    let abs: Vec<f64> = counted.iter().map(|r| f(r, "abs_error_g")).collect();
    let tabs: Vec<f64> = counted.iter().map(|r| f(r, "true_error_g").abs()).collect();
    let err: Vec<f64> = counted.iter().map(|r| f(r, "error_g")).collect();
    for r in &counted {
        let e = f(r, "final_g") - f(r, "target_g");
        assert!(
            (e - f(r, "error_g")).abs() < 1e-9,
            "{what}: error_g = final - target"
        );
    }
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let max = |v: &[f64]| v.iter().copied().reduce(f64::max);
    assert_eq!(
        group["pours"].as_u64().unwrap() as usize,
        rows.len(),
        "{what}"
    );
    assert_eq!(
        group["counted"].as_u64().unwrap() as usize,
        counted.len(),
        "{what}"
    );
    assert_eq!(
        group["failed"].as_u64().unwrap() as usize,
        rows.len() - counted.len(),
        "{what}"
    );
    for (key, want) in [
        ("mean_abs_g", mean(&abs)),
        ("max_abs_g", max(&abs)),
        ("mean_error_g", mean(&err)),
        ("mean_abs_true_g", mean(&tabs)),
        ("max_abs_true_g", max(&tabs)),
    ] {
        let got = num(&group[key]);
        match (got, want) {
            (Some(g), Some(w)) => assert!((g - w).abs() < 1e-9, "{what} {key}: {g} vs {w}"),
            (None, None) => {}
            _ => panic!("{what} {key}: {got:?} vs {want:?}"),
        }
    }
}

/// Every group of `summary` (a summary.json) against `csv` (a results.csv).
fn check_summary_against_csv(summary: &Value, csv: &Path) {
    let rows = read_csv(csv);
    let all: Vec<&BTreeMap<String, String>> = rows.iter().collect();
    check_group(&summary["overall"], &all, "overall");
    for s in summary["by_substance"].as_array().unwrap() {
        let name = s["substance"].as_str().unwrap();
        let mine: Vec<_> = rows.iter().filter(|r| r["substance"] == name).collect();
        assert!(!mine.is_empty());
        check_group(s, &mine, name);
    }
    for t in summary["by_target"].as_array().unwrap() {
        let target = t["target_g"].as_f64().unwrap();
        let mine: Vec<_> = rows
            .iter()
            .filter(|r| r["target_g"].parse::<f64>().unwrap() == target)
            .collect();
        check_group(t, &mine, &format!("{target} g"));
    }
    let mut cells = 0;
    for c in summary["cells"].as_array().unwrap() {
        let name = c["substance"].as_str().unwrap();
        let target = c["target_g"].as_f64().unwrap();
        let mine: Vec<_> = rows
            .iter()
            .filter(|r| r["substance"] == name && r["target_g"].parse::<f64>().unwrap() == target)
            .collect();
        cells += mine.len();
        check_group(c, &mine, &format!("{name} {target} g"));
    }
    assert_eq!(cells, rows.len(), "the cells cover every pour once");
}

#[test]
fn a_small_grid_runs_writes_its_files_and_its_summary_matches_the_csv() {
    let grid = small_grid();
    let mut cases = grid.cases().unwrap();
    assert_eq!(cases.len(), 4);
    mark_traces(&mut cases, 1);
    let f = factory(&grid.substances, ControlConfig::default());
    let results = run(&cases, &f, &LockstepConfig::default(), 2);

    assert_eq!(results.len(), 4);
    for (r, c) in results.iter().zip(&cases) {
        assert_eq!(&r.case, c, "results come back in the cases' order");
        assert_eq!(r.status, PourStatus::Done, "{}", r.summary_line());
        assert_eq!(r.stop_reason, Some(StopReason::StopWeight));
        let (fin, tru) = (r.final_g.unwrap(), r.true_g.unwrap());
        assert_eq!(r.error_g, Some(fin - 75.0));
        assert_eq!(r.abs_error_g, Some((fin - 75.0).abs()));
        // The plan's stop weight is at the fit's mean flow; a flow-aware calibration (water's)
        // rotates back at the stop weight for the flow of the moment, within its flow range.
        let cal = robocap::stop::owe::load_for(
            &project().join(VIRTUAL_RIG_CALIBRATION),
            c.substance.name(),
        )
        .unwrap();
        let slack = match cal.flow_range_g_s {
            Some([lo, hi]) if cal.has_flow() => cal.c3.abs() * (hi - lo),
            _ => 0.0,
        };
        assert!(
            r.estimate_at_stop_g.unwrap() >= r.stop_weight_g.unwrap() - slack - 1e-9,
            "{}",
            r.summary_line()
        );
        assert!(fin > 20.0 && tru > 20.0, "{}", r.summary_line());
        assert!(r.seconds > 5.0 && r.seconds < 90.0);
        assert_eq!(r.trace.is_some(), c.keep_trace);
    }
    assert_eq!(results.iter().filter(|r| r.trace.is_some()).count(), 2);

    let out = tempfile::tempdir().unwrap();
    let csv = out.path().join("results.csv");
    std::fs::write(&csv, results_csv(&results)).unwrap();
    let summary = summarize(&results);
    let json = out.path().join("summary.json");
    std::fs::write(&json, serde_json::to_string_pretty(&summary).unwrap()).unwrap();
    save_fig8(&out.path().join("fig8.png"), &results).unwrap();
    let traces = save_traces(out.path(), &results).unwrap();
    assert_eq!(traces.len(), 2);
    for p in traces.iter().chain([&out.path().join("fig8.png")]) {
        let bytes = std::fs::read(p).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{}", p.display());
    }
    assert!(out.path().join("traces/water-75-1.png").exists());
    assert!(out.path().join("traces/rice-75-1.png").exists());

    assert_eq!(summary.overall.pours, 4);
    assert_eq!(summary.overall.counted, 4);
    assert_eq!(summary.by_substance.len(), 2);
    assert_eq!(summary.cells.len(), 2);
    assert!(summary.failures.is_empty());
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    check_summary_against_csv(&doc, &csv);
}

#[test]
fn the_same_grid_gives_the_same_pours_on_any_number_of_threads() {
    let grid = small_grid();
    let cases = grid.cases().unwrap();
    let f = factory(&grid.substances, ControlConfig::default());
    let a = run(&cases, &f, &LockstepConfig::default(), 2);
    let b = run(&grid.cases().unwrap(), &f, &LockstepConfig::default(), 1);
    assert_eq!(results_csv(&a), results_csv(&b));
    // Every pour differs: own seed, own fill, own result.
    let finals: Vec<f64> = a.iter().map(|r| r.final_g.unwrap()).collect();
    for (i, x) in finals.iter().enumerate() {
        assert!(!finals[..i].contains(x), "{finals:?}");
    }
    // Another base seed, other pours.
    let other = GridConfig {
        seed: 8,
        ..grid.clone()
    }
    .cases()
    .unwrap();
    assert!(other.iter().zip(&cases).all(|(x, y)| x.seed != y.seed));
}

#[test]
fn aborted_unfinished_and_unset_up_pours_are_failures_and_limit_stops_are_counted() {
    let grid = GridConfig {
        substances: vec![Substance::Water],
        targets_g: vec![50.0],
        repeats: 1,
        ..GridConfig::default()
    };
    let cases = grid.cases().unwrap();
    let lockstep = LockstepConfig::default();

    // Never ready in time: the window needs 0.1 s of samples.
    let not_ready = factory(
        &grid.substances,
        ControlConfig {
            ready_min_s: 0.0,
            start_timeout_s: 0.05,
            ..ControlConfig::default()
        },
    );
    let aborted = run(&cases, &not_ready, &lockstep, 1).remove(0);
    assert_eq!(
        aborted.status,
        PourStatus::Aborted,
        "{}",
        aborted.summary_line()
    );
    assert_eq!(aborted.fault, Some("not_ready"));
    assert!(!aborted.counted());

    // A 2 deg tilt limit: rotates back at the limit, settles, and the pour counts.
    let tiny_angle = factory(
        &grid.substances,
        ControlConfig {
            max_angle_deg: 2.0,
            ..ControlConfig::default()
        },
    );
    let limit = run(&cases, &tiny_angle, &lockstep, 1).remove(0);
    assert_eq!(limit.status, PourStatus::Limit, "{}", limit.summary_line());
    assert_eq!(limit.stop_reason, Some(StopReason::MaxAngle));
    assert!(limit.counted());
    assert!(limit.error_g.unwrap() < -40.0, "nothing poured at 2 deg");

    // Cut off by the runner.
    let ok = factory(&grid.substances, ControlConfig::default());
    let short = LockstepConfig {
        max_s: 3.0,
        ..LockstepConfig::default()
    };
    let unfinished = run(&cases, &ok, &short, 1).remove(0);
    assert_eq!(unfinished.status, PourStatus::Unfinished);
    assert!(unfinished
        .message
        .as_deref()
        .unwrap()
        .contains("after 3.0 s"));

    // No controller.
    let none = run_cases(
        &cases,
        &|_| anyhow::bail!("no controller today"),
        &lockstep,
        1,
        |_, _| {},
    )
    .remove(0);
    assert_eq!(none.status, PourStatus::Error);
    assert!(none
        .message
        .as_deref()
        .unwrap()
        .contains("no controller today"));

    let all = vec![aborted, limit, unfinished, none];
    let s = summarize(&all);
    assert_eq!(s.overall.pours, 4);
    assert_eq!(s.overall.counted, 1);
    assert_eq!(s.overall.failed, 3);
    assert_eq!(s.overall.limit_stops, 1);
    assert_eq!(s.cells.len(), 1);
    assert_eq!(s.cells[0].stats.failed, 3);
    assert_eq!(s.overall.mean_abs_g, all[1].abs_error_g);
    let statuses: Vec<PourStatus> = s.failures.iter().map(|f| f.status).collect();
    assert_eq!(
        statuses,
        [
            PourStatus::Aborted,
            PourStatus::Unfinished,
            PourStatus::Error
        ]
    );
    let table =
        robocap::eval::pour_eval::summary_table(&s, robocap::eval::pour_eval::TableBasis::Scale);
    assert!(table.contains("!3"), "{table}");
    let csv = results_csv(&all);
    for status in ["aborted", "limit", "unfinished", "error"] {
        assert!(csv.contains(&format!(",{status},")), "{csv}");
    }
}

#[test]
fn the_cli_runs_one_pour_and_writes_its_files() {
    let out = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "eval-pour",
            "--repeats",
            "1",
            "--substances",
            "water",
            "--targets",
            "50",
            "--traces",
            "1",
            "--out",
        ])
        .arg(out.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for needle in ["1 pours", "50 g", "water", "overall: mean |error|", "truth"] {
        assert!(stdout.contains(needle), "missing {needle:?} in:\n{stdout}");
    }
    let csv = out.path().join("results.csv");
    let rows = read_csv(&csv);
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["id"], "water-50-1");
    assert!(out.path().join("fig8.png").exists());
    assert!(out.path().join("traces/water-50-1.png").exists());
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(doc["settings"]["calibration"], "calibration/sim");
    check_summary_against_csv(&doc, &csv);

    let help = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .args(["eval-pour", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    for needle in ["settles", "virtual time", "calibration/sim", "--traces"] {
        assert!(help.contains(needle), "missing {needle:?} in --help");
    }
}

#[test]
fn the_behaviour_cloning_baseline_runs_through_the_same_harness() {
    let out = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "eval-pour",
            "--policy",
            "bc",
            "--repeats",
            "2",
            "--substances",
            "rice",
        ])
        .args(["--targets", "75", "--traces", "0", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["settings"]["policy"], "bc");
    let csv = std::fs::read_to_string(out.path().join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "a header and two pours:\n{csv}");
    assert!(
        csv.contains("policy"),
        "BC pours rotate back on the policy:\n{csv}"
    );
}
