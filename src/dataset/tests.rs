//! Unit tests of the reader's error reporting and the writer's refusals. Each test builds a
//! small trial in a temporary directory, breaks it in one way, and checks that the error names
//! the right file, line and column.

use std::fs;
use std::path::{Path, PathBuf};

use super::*;

const META: &str = "{\n  \"substance\": \"water\",\n  \"container\": \"pp\"\n}\n";

fn cap_header() -> String {
    let mut h = "t_s".to_owned();
    for e in 0..ELECTRODES {
        h.push_str(&format!(",e{e}"));
    }
    h
}

/// A data row at `t_s = i / 100` with counts `600 + i + e`.
fn cap_row(i: usize) -> String {
    let mut r = format!("{}", i as f64 / 100.0);
    for e in 0..ELECTRODES {
        r.push_str(&format!(",{}", 600 + i + e));
    }
    r
}

fn cap_csv(rows: usize) -> String {
    let mut s = cap_header();
    s.push('\n');
    for i in 0..rows {
        s.push_str(&cap_row(i));
        s.push('\n');
    }
    s
}

/// `<tmp>/trials/<id>/` holding `files`.
fn trial_dir(root: &Path, id: &str, files: &[(&str, &str)]) -> PathBuf {
    let dir = root.join(TRIALS_DIR).join(id);
    fs::create_dir_all(&dir).unwrap();
    for (name, text) in files {
        fs::write(dir.join(name), text).unwrap();
    }
    dir
}

/// Loads a trial made of `files` (meta.json and capacitance.csv defaulted unless given, a
/// `None` text meaning "leave the file out") and returns its error.
fn load_err(files: &[(&str, Option<&str>)]) -> (TrialError, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let cap = cap_csv(5);
    let mut all: Vec<(&str, Option<&str>)> =
        vec![(META_FILE, Some(META)), (CAPACITANCE_FILE, Some(&cap))];
    for (name, text) in files {
        match all.iter_mut().find(|(n, _)| n == name) {
            Some(slot) => slot.1 = *text,
            None => all.push((name, *text)),
        }
    }
    let present: Vec<(&str, &str)> = all.iter().filter_map(|(n, t)| t.map(|t| (*n, t))).collect();
    let dir = trial_dir(tmp.path(), "t1", &present);
    let err = Trial::load(&dir).expect_err("the trial should be rejected");
    // Keep only the path relative to the trial directory: the tempdir is gone after return.
    let file = err.file.strip_prefix(&dir).unwrap().to_path_buf();
    (err, file)
}

#[track_caller]
fn check(
    (err, file): (TrialError, PathBuf),
    want_file: &str,
    line: Option<u64>,
    column: Option<&str>,
    needle: &str,
) {
    assert_eq!(file, Path::new(want_file), "{err}");
    assert_eq!(err.line, line, "{err}");
    assert_eq!(err.column.as_deref(), column, "{err}");
    assert!(
        err.message.contains(needle),
        "message {:?} should contain {needle:?}",
        err.message
    );
}

/// capacitance.csv of 5 good rows with line `line` (1-based; 1 = header) replaced.
fn cap_with_line(line: usize, text: &str) -> String {
    let mut lines: Vec<String> = cap_csv(5).lines().map(str::to_owned).collect();
    lines[line - 1] = text.to_owned();
    lines.join("\n") + "\n"
}

// ---------------------------------------------------------------------------------------------
// Missing files

#[test]
fn missing_meta_json_names_the_file() {
    check(
        load_err(&[(META_FILE, None)]),
        META_FILE,
        None,
        None,
        "missing",
    );
}

#[test]
fn missing_capacitance_names_the_file() {
    check(
        load_err(&[(CAPACITANCE_FILE, None)]),
        CAPACITANCE_FILE,
        None,
        None,
        "missing",
    );
}

#[test]
fn optional_files_may_be_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = trial_dir(
        tmp.path(),
        "only-required",
        &[(META_FILE, META), (CAPACITANCE_FILE, &cap_csv(3))],
    );
    let trial = Trial::load(&dir).unwrap();
    assert_eq!(trial.id, "only-required");
    assert_eq!(trial.capacitance.len(), 3);
    assert_eq!(trial.capacitance.counts[2][9], 611.0);
    assert!(trial.weight.is_none() && trial.arm.is_none());
    assert_eq!(trial.weight_at(0.0), None);
}

// ---------------------------------------------------------------------------------------------
// Headers

#[test]
fn first_column_must_be_t_s() {
    let cap = cap_with_line(1, &cap_header().replace("t_s", "time"));
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&cap))]),
        CAPACITANCE_FILE,
        Some(1),
        Some("t_s"),
        "first column must be `t_s`, found \"time\"",
    );
    let weight = "grams,t_s\n1,0\n";
    check(
        load_err(&[(WEIGHT_FILE, Some(weight))]),
        WEIGHT_FILE,
        Some(1),
        Some("t_s"),
        "first column",
    );
}

#[test]
fn missing_electrode_column_is_a_wrong_electrode_count() {
    // Nine electrodes: the header and the rows agree, so only the header check can catch it.
    let mut csv = "t_s,e0,e1,e2,e3,e4,e5,e6,e7,e8\n".to_owned();
    csv.push_str("0,1,2,3,4,5,6,7,8,9\n");
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&csv))]),
        CAPACITANCE_FILE,
        Some(1),
        Some("e9"),
        "wrong electrode count",
    );
}

#[test]
fn misnamed_electrode_column_is_named() {
    let cap = cap_with_line(1, &cap_header().replace("e3", "x3"));
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&cap))]),
        CAPACITANCE_FILE,
        Some(1),
        Some("e3"),
        "wrong electrode count",
    );
    // Ten electrodes but out of order: a bad header, not a count problem.
    let cap = cap_with_line(1, &cap_header().replace("e3,e4", "e4,e3"));
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&cap))]),
        CAPACITANCE_FILE,
        Some(1),
        Some("e3"),
        "column 5 is \"e4\" instead of `e3`",
    );
}

#[test]
fn eleventh_electrode_is_a_wrong_electrode_count() {
    let mut csv = format!("{},e10\n", cap_header());
    csv.push_str(&format!("{},5\n", cap_row(0)));
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&csv))]),
        CAPACITANCE_FILE,
        Some(1),
        Some("e10"),
        "11 electrode columns",
    );
}

#[test]
fn duplicate_and_empty_header_names_are_rejected() {
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams,grams\n0,1,2\n"))]),
        WEIGHT_FILE,
        Some(1),
        Some("grams"),
        "appears twice",
    );
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams,\n0,1,\n"))]),
        WEIGHT_FILE,
        Some(1),
        None,
        "header field 3 is empty",
    );
}

#[test]
fn weight_needs_grams_and_arm_needs_angle_deg() {
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,g\n0,1\n"))]),
        WEIGHT_FILE,
        Some(1),
        Some("grams"),
        "no `grams` column",
    );
    check(
        load_err(&[(ARM_FILE, Some("t_s,phase\n0,forward\n"))]),
        ARM_FILE,
        Some(1),
        Some("angle_deg"),
        "no `angle_deg` column",
    );
}

#[test]
fn extra_columns_are_kept_in_file_order() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cap = format!("{},note,temp_c\n", cap_header());
    cap.push_str(&format!("{},start,21.5\n", cap_row(0)));
    cap.push_str(&format!(
        "{},\"a, \"\"quoted\"\"\nnote\",21.50\n",
        cap_row(1)
    ));
    let weight = "t_s,raw,grams,flag\n0,100,0.5,x\n0.01,101,0.25,\n";
    let arm = "t_s,angle_deg,speed,phase\n0,0,9,forward\n0.5,4.5,9,back\n1,9,0,\n";
    let dir = trial_dir(
        tmp.path(),
        "x",
        &[
            (META_FILE, META),
            (CAPACITANCE_FILE, &cap),
            (WEIGHT_FILE, weight),
            (ARM_FILE, arm),
        ],
    );
    let t = Trial::load(&dir).unwrap();
    assert_eq!(t.capacitance.extra.names, ["note", "temp_c"]);
    assert_eq!(
        t.capacitance.extra.values,
        [
            vec!["start".to_owned(), "a, \"quoted\"\nnote".to_owned()],
            vec!["21.5".to_owned(), "21.50".to_owned()],
        ]
    );
    let w = t.weight.as_ref().unwrap();
    assert_eq!(w.grams, [0.5, 0.25]);
    assert_eq!(w.extra.names, ["raw", "flag"]);
    assert_eq!(w.extra.column("flag").unwrap(), ["x", ""]);
    let a = t.arm.as_ref().unwrap();
    assert_eq!(a.angle_deg, [0.0, 4.5, 9.0]);
    assert_eq!(
        a.phase,
        [Some(ArmPhase::Forward), Some(ArmPhase::Back), None]
    );
    assert_eq!(a.extra.names, ["speed"]);
}

// ---------------------------------------------------------------------------------------------
// Rows and cells

#[test]
fn wrong_field_count_names_the_line() {
    let cap = cap_with_line(4, "0.02,1,2,3");
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&cap))]),
        CAPACITANCE_FILE,
        Some(4),
        None,
        "expected 11 fields like the header, found 4",
    );
}

#[test]
fn non_number_names_line_and_column() {
    let mut fields: Vec<String> = cap_row(3).split(',').map(str::to_owned).collect();
    fields[4] = "abc".to_owned(); // column e3
    let cap = cap_with_line(5, &fields.join(","));
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&cap))]),
        CAPACITANCE_FILE,
        Some(5),
        Some("e3"),
        "not a number: \"abc\"",
    );
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams\n0,1\n0.01,\n"))]),
        WEIGHT_FILE,
        Some(3),
        Some("grams"),
        "empty cell",
    );
    check(
        load_err(&[(ARM_FILE, Some("t_s,angle_deg\n0,1\nx,2\n"))]),
        ARM_FILE,
        Some(3),
        Some("t_s"),
        "not a number: \"x\"",
    );
    // No trimming: a space is not part of a number.
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams\n0, 1\n"))]),
        WEIGHT_FILE,
        Some(2),
        Some("grams"),
        "not a number: \" 1\"",
    );
}

#[test]
fn non_finite_values_are_rejected() {
    let cases: [(&str, String, u64, &str); 5] = [
        (
            CAPACITANCE_FILE,
            cap_with_line(3, &cap_row(1).replacen("0.01", "NaN", 1)),
            3,
            "t_s",
        ),
        (
            CAPACITANCE_FILE,
            cap_with_line(
                2,
                &(cap_row(0).rsplit_once(',').unwrap().0.to_owned() + ",inf"),
            ),
            2,
            "e9",
        ),
        // Finite as text but not as an f32 count.
        (
            CAPACITANCE_FILE,
            cap_with_line(2, &cap_row(0).replacen(",600,", ",1e39,", 1)),
            2,
            "e0",
        ),
        (
            WEIGHT_FILE,
            "t_s,grams\n0,1\n1,-infinity\n".to_owned(),
            3,
            "grams",
        ),
        (
            ARM_FILE,
            "t_s,angle_deg\n0,nan\n".to_owned(),
            2,
            "angle_deg",
        ),
    ];
    for (file, text, line, column) in cases {
        check(
            load_err(&[(file, Some(&text))]),
            file,
            Some(line),
            Some(column),
            "is not a finite number",
        );
    }
}

#[test]
fn time_must_strictly_increase() {
    let cap = cap_with_line(4, &cap_row(0).replacen('0', "0.005", 1));
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&cap))]),
        CAPACITANCE_FILE,
        Some(4),
        Some("t_s"),
        "0.005 goes back from 0.01 on line 3",
    );
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams\n0,1\n0.5,1\n0.5,2\n"))]),
        WEIGHT_FILE,
        Some(4),
        Some("t_s"),
        "0.5 repeats 0.5 on line 3",
    );
}

#[test]
fn empty_capacitance_is_an_error() {
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&(cap_header() + "\n")))]),
        CAPACITANCE_FILE,
        None,
        None,
        "no samples",
    );
    check(
        load_err(&[(CAPACITANCE_FILE, Some(""))]),
        CAPACITANCE_FILE,
        Some(1),
        None,
        "the file is empty",
    );
}

#[test]
fn crlf_and_trailing_blank_lines_are_accepted() {
    let tmp = tempfile::tempdir().unwrap();
    let lf = cap_csv(4);
    let crlf = lf.replace('\n', "\r\n") + "\r\n\r\n";
    // With a byte-order mark.
    let weight = "\u{feff}t_s,grams\r\n0,1\r\n0.01,2\r\n";
    let a = Trial::load(&trial_dir(
        tmp.path(),
        "a",
        &[(META_FILE, META), (CAPACITANCE_FILE, &lf)],
    ))
    .unwrap();
    let b = Trial::load(&trial_dir(
        tmp.path(),
        "a2",
        &[
            (META_FILE, &META.replace('\n', "\r\n")),
            (CAPACITANCE_FILE, &crlf),
            (WEIGHT_FILE, weight),
        ],
    ))
    .unwrap();
    assert_eq!(a.capacitance, b.capacitance);
    assert_eq!(a.meta, b.meta);
    assert_eq!(b.weight.unwrap().grams, [1.0, 2.0]);
}

#[test]
fn blank_line_inside_the_data_is_rejected() {
    let cap = cap_with_line(4, "");
    check(
        load_err(&[(CAPACITANCE_FILE, Some(&cap))]),
        CAPACITANCE_FILE,
        Some(4),
        None,
        "empty line",
    );
    check(
        load_err(&[(WEIGHT_FILE, Some("\nt_s,grams\n0,1\n"))]),
        WEIGHT_FILE,
        Some(1),
        None,
        "expected the header",
    );
}

#[test]
fn lines_are_counted_through_quoted_multi_line_cells() {
    // Record on lines 2-4 (a cell with two newlines), the bad record on line 5.
    let text = "t_s,grams,note\n0,1,\"a\nb\nc\"\n0.01,zz,\n";
    check(
        load_err(&[(WEIGHT_FILE, Some(text))]),
        WEIGHT_FILE,
        Some(5),
        Some("grams"),
        "\"zz\"",
    );
    // CRLF files too.
    check(
        load_err(&[(WEIGHT_FILE, Some(&text.replace('\n', "\r\n")))]),
        WEIGHT_FILE,
        Some(5),
        Some("grams"),
        "\"zz\"",
    );
}

#[test]
fn quoting_mistakes_are_rejected() {
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams,note\n0,1,ab\"c\n"))]),
        WEIGHT_FILE,
        Some(2),
        Some("note"),
        "stray",
    );
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams,note\n0,1,\"abc\n0.01,2,x\n"))]),
        WEIGHT_FILE,
        Some(2),
        Some("note"),
        "never closed",
    );
    check(
        load_err(&[(WEIGHT_FILE, Some("t_s,grams,note\n0,1,\"ab\"c\n"))]),
        WEIGHT_FILE,
        Some(2),
        Some("note"),
        "after the closing quote",
    );
}

#[test]
fn bad_phase_is_named() {
    check(
        load_err(&[(
            ARM_FILE,
            Some("t_s,angle_deg,phase\n0,0,forward\n1,2,Forward\n"),
        )]),
        ARM_FILE,
        Some(3),
        Some("phase"),
        "\"Forward\"",
    );
    let tmp = tempfile::tempdir().unwrap();
    let dir = trial_dir(
        tmp.path(),
        "p",
        &[
            (META_FILE, META),
            (CAPACITANCE_FILE, &cap_csv(2)),
            (ARM_FILE, "t_s,angle_deg\n0,0\n1,2\n"),
        ],
    );
    assert_eq!(Trial::load(&dir).unwrap().arm.unwrap().phase, [None, None]);
}

#[test]
fn invalid_utf8_names_the_line() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = trial_dir(tmp.path(), "u", &[(META_FILE, META)]);
    let mut bytes = cap_csv(3).into_bytes();
    let at = bytes.len() - 3;
    bytes[at] = 0xff; // in the last row, line 4
    fs::write(dir.join(CAPACITANCE_FILE), bytes).unwrap();
    let err = Trial::load(&dir).unwrap_err();
    assert_eq!(err.file, dir.join(CAPACITANCE_FILE));
    assert_eq!(err.line, Some(4));
    assert!(err.message.contains("UTF-8"));
}

#[test]
fn counts_are_whole_touchread_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = format!("{}\n0,0,602,600.0,65535,5,6,7,8,9,10\n", cap_header());
    let dir = trial_dir(
        tmp.path(),
        "f",
        &[(META_FILE, META), (CAPACITANCE_FILE, &cap)],
    );
    let c = Trial::load(&dir).unwrap().capacitance.counts[0];
    assert_eq!(c[..4], [0.0, 602.0, 600.0, 65535.0]);
    // Issue 15.2: a count the board cannot send is refused naming file, line and column.
    for (n, bad) in ["-5", "70000", "600.5", "1e-3", "65536"].iter().enumerate() {
        let cap = format!(
            "{}\n0,1,2,3,4,5,6,7,8,9,10\n0.01,1,2,3,4,{bad},6,7,8,9,10\n",
            cap_header()
        );
        let dir = trial_dir(
            tmp.path(),
            &format!("bad{n}"),
            &[(META_FILE, META), (CAPACITANCE_FILE, &cap)],
        );
        let err = Trial::load(&dir).unwrap_err();
        assert_eq!(err.file, dir.join(CAPACITANCE_FILE), "{bad}");
        assert_eq!(err.line, Some(3), "{bad}");
        assert_eq!(err.column.as_deref(), Some("e4"), "{bad}");
        assert!(
            err.message.contains("touchRead count"),
            "{bad}: {}",
            err.message
        );
    }
}

#[test]
fn a_file_cut_inside_its_last_line_is_refused() {
    // Issue 15.2: `...,555,6` where the writer wrote `...,555,682\n`.
    let tmp = tempfile::tempdir().unwrap();
    let whole = format!(
        "{}\n0,1,2,3,4,5,6,7,8,555,682\n0.01,1,2,3,4,5,6,7,8,555,682\n",
        cap_header()
    );
    let cut = &whole[..whole.len() - 3];
    assert!(cut.ends_with(",555,6"));
    let dir = trial_dir(
        tmp.path(),
        "cut",
        &[(META_FILE, META), (CAPACITANCE_FILE, cut)],
    );
    let err = Trial::load(&dir).unwrap_err();
    assert_eq!(err.file, dir.join(CAPACITANCE_FILE));
    assert_eq!(err.line, Some(3));
    assert!(
        err.message.contains("does not end in a newline"),
        "{}",
        err.message
    );
    // The same for the other series and for a file of only a header.
    let weight = "t_s,grams\n0,1\n0.01,2";
    let dir = trial_dir(
        tmp.path(),
        "cutw",
        &[
            (META_FILE, META),
            (CAPACITANCE_FILE, &whole),
            (WEIGHT_FILE, weight),
        ],
    );
    let err = Trial::load(&dir).unwrap_err();
    assert_eq!((err.file, err.line), (dir.join(WEIGHT_FILE), Some(3)));
    let dir = trial_dir(
        tmp.path(),
        "cuth",
        &[(META_FILE, META), (CAPACITANCE_FILE, &cap_header())],
    );
    assert!(Trial::load(&dir)
        .unwrap_err()
        .to_string()
        .contains("does not end in a newline"));
}

#[test]
fn meta_invalid_json_has_the_line() {
    let text = "{\n  \"substance\": \"water\"\n  \"container\": \"pp\"\n}\n";
    check(
        load_err(&[(META_FILE, Some(text))]),
        META_FILE,
        Some(3),
        None,
        "invalid JSON: expected `,` or `}` after the value, found '\"' (at character 3)",
    );
    check(
        load_err(&[(META_FILE, Some(""))]),
        META_FILE,
        Some(1),
        None,
        "empty",
    );
}

#[test]
fn meta_missing_required_keys_are_named() {
    check(
        load_err(&[(META_FILE, Some("{\"container\": \"pp\"}"))]),
        META_FILE,
        None,
        Some("substance"),
        "missing required key `substance`",
    );
    check(
        load_err(&[(META_FILE, Some("{\"substance\": \"oil\"}"))]),
        META_FILE,
        None,
        Some("container"),
        "missing required key `container`",
    );
}

#[test]
fn meta_wrong_types_name_the_key_and_line() {
    let with = |extra: &str| {
        format!("{{\n  \"substance\": \"water\",\n  \"container\": \"pp\",\n  {extra}\n}}\n")
    };
    let cases = [
        (
            "\"fill_g\": \"150\"",
            "fill_g",
            "must be a number (or null), found the string \"150\"",
        ),
        (
            "\"day\": -1",
            "day",
            "whole number from 0 to 4294967295, found -1",
        ),
        ("\"iteration\": 2.5", "iteration", "found 2.5"),
        ("\"day\": 5000000000", "day", "found 5000000000"),
        (
            "\"split\": 3",
            "split",
            "must be a string (or null), found the number 3",
        ),
        ("\"stop_s\": [1]", "stop_s", "found an array"),
    ];
    for (member, key, needle) in cases {
        check(
            load_err(&[(META_FILE, Some(&with(member)))]),
            META_FILE,
            Some(4),
            Some(key),
            needle,
        );
    }
    check(
        load_err(&[(META_FILE, Some("{\"substance\": 5, \"container\": \"pp\"}"))]),
        META_FILE,
        Some(1),
        Some("substance"),
        "must be a string, found the number 5",
    );
    check(
        load_err(&[(
            META_FILE,
            Some("{\"substance\": \"\", \"container\": \"pp\"}"),
        )]),
        META_FILE,
        Some(1),
        Some("substance"),
        "must not be empty",
    );
}

#[test]
fn meta_duplicate_key_is_an_error() {
    let text =
        "{\n  \"substance\": \"water\",\n  \"container\": \"pp\",\n  \"substance\": \"oil\"\n}";
    check(
        load_err(&[(META_FILE, Some(text))]),
        META_FILE,
        Some(4),
        None,
        "duplicate key \"substance\"",
    );
}

#[test]
fn meta_known_and_extra_keys_are_read() {
    let tmp = tempfile::tempdir().unwrap();
    let text = r#"{"operator": "ab", "substance": "rice", "container": "pp", "fill_g": 150,
        "day": 2, "iteration": 7, "target_g": 42.5, "stop_s": 11.25, "final_g": null,
        "split": "test", "notes": {"spill": true}}"#;
    let dir = trial_dir(
        tmp.path(),
        "m",
        &[(META_FILE, text), (CAPACITANCE_FILE, &cap_csv(1))],
    );
    let meta = Trial::load(&dir).unwrap().meta;
    let mut expected = TrialMeta::new("rice", "pp");
    expected.fill_g = Some(150.0);
    expected.day = Some(2);
    expected.iteration = Some(7);
    expected.target_g = Some(42.5);
    expected.stop_s = Some(11.25);
    expected.split = Some("test".to_owned());
    expected.extra.insert("operator".into(), "ab".into());
    expected
        .extra
        .insert("notes".into(), serde_json::json!({"spill": true}));
    assert_eq!(meta, expected);
}

#[test]
fn meta_is_written_known_keys_first() {
    let mut meta = TrialMeta::new("rice", "pp");
    meta.extra.insert("aaa".into(), 1.into());
    meta.final_g = Some(0.1 + 0.2);
    meta.day = Some(3);
    let text = meta::meta_json(&meta);
    assert_eq!(
        text,
        "{\n  \"substance\": \"rice\",\n  \"container\": \"pp\",\n  \"day\": 3,\n  \
         \"final_g\": 0.30000000000000004,\n  \"aaa\": 1\n}\n"
    );
}

// ---------------------------------------------------------------------------------------------
// dataset.json and whole datasets

fn info_err(text: Option<&str>) -> TrialError {
    let tmp = tempfile::tempdir().unwrap();
    fs::create_dir_all(tmp.path().join(TRIALS_DIR)).unwrap();
    if let Some(text) = text {
        fs::write(tmp.path().join(INFO_FILE), text).unwrap();
    }
    match Dataset::load(tmp.path()) {
        Err(DatasetError::BadInfo(e)) => {
            assert_eq!(e.file, tmp.path().join(INFO_FILE));
            e
        }
        other => panic!("expected BadInfo, got {other:?}"),
    }
}

#[test]
fn dataset_json_is_checked() {
    let e = info_err(Some(
        "{\n  \"format\": \"robocap-dataset/2\",\n  \"kind\": \"pour\"\n}",
    ));
    assert_eq!((e.line, e.column.as_deref()), (Some(2), Some("format")));
    assert!(e
        .message
        .contains("unsupported format the string \"robocap-dataset/2\""));

    let e = info_err(Some(
        "{\"format\": \"robocap-dataset/1\",\n\"kind\": \"pick\"}",
    ));
    assert_eq!((e.line, e.column.as_deref()), (Some(2), Some("kind")));
    assert!(e.message.contains("\"pour\" or \"grasp\", found \"pick\""));

    let e = info_err(Some("{\"format\": \"robocap-dataset/1\"}"));
    assert_eq!((e.line, e.column.as_deref()), (None, Some("kind")));

    let e = info_err(Some("{\"kind\": \"pour\"}"));
    assert_eq!(e.column.as_deref(), Some("format"));

    let e = info_err(Some(
        "{\"format\": \"robocap-dataset/1\", \"kind\": \"pour\",}",
    ));
    assert_eq!(e.line, Some(1));
    assert!(e.message.starts_with("invalid JSON"));

    let e = info_err(None);
    assert!(e.message.contains("missing dataset.json"), "{e}");
}

#[test]
fn dataset_json_extra_keys_are_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let text = r#"{"format": "robocap-dataset/1", "kind": "grasp", "electrodes": 10,
                   "source": "x", "rate_hz": 100.0}"#;
    fs::write(tmp.path().join(INFO_FILE), text).unwrap();
    fs::create_dir(tmp.path().join(TRIALS_DIR)).unwrap();
    let ds = Dataset::load(tmp.path()).unwrap();
    assert_eq!(ds.info.kind, TrialKind::Grasp);
    assert_eq!(ds.info.extra.len(), 3);
    assert_eq!(ds.info.extra["electrodes"], serde_json::json!(10));
    assert_eq!(ds.info.extra["rate_hz"], serde_json::json!(100.0));
    assert!(ds.trials.is_empty());
}

fn write_info(root: &Path) {
    fs::write(
        root.join(INFO_FILE),
        "{\"format\": \"robocap-dataset/1\", \"kind\": \"pour\"}\n",
    )
    .unwrap();
}

#[test]
fn dataset_load_reports_every_bad_trial() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    write_info(root);
    let good_meta = |s: &str| format!("{{\"substance\": \"{s}\", \"container\": \"pp\"}}");
    trial_dir(
        root,
        "good-1",
        &[
            (META_FILE, &good_meta("water")),
            (CAPACITANCE_FILE, &cap_csv(3)),
        ],
    );
    trial_dir(
        root,
        "good-2",
        &[
            (META_FILE, &good_meta("oil")),
            (CAPACITANCE_FILE, &cap_csv(4)),
        ],
    );
    // 1: a non-number in e3 on line 5.
    let mut fields: Vec<String> = cap_row(3).split(',').map(str::to_owned).collect();
    fields[4] = "abc".to_owned();
    trial_dir(
        root,
        "bad-a",
        &[
            (META_FILE, &good_meta("rice")),
            (CAPACITANCE_FILE, &cap_with_line(5, &fields.join(","))),
        ],
    );
    // 2: no meta.json.
    trial_dir(root, "bad-b", &[(CAPACITANCE_FILE, &cap_csv(3))]);
    // 3: weight going backwards.
    trial_dir(
        root,
        "bad-c",
        &[
            (META_FILE, &good_meta("rice")),
            (CAPACITANCE_FILE, &cap_csv(3)),
            (WEIGHT_FILE, "t_s,grams\n1,0\n0,0\n"),
        ],
    );
    // Hidden entries (a staging directory, an editor's file) are not trials.
    trial_dir(root, ".bad-d.partial", &[(CAPACITANCE_FILE, "junk")]);
    fs::write(root.join(TRIALS_DIR).join(".DS_Store"), "x").unwrap();

    let err = Dataset::load(root).unwrap_err();
    let DatasetError::BadTrials(errors) = &err else {
        panic!("expected BadTrials, got {err:?}");
    };
    let trials = root.join(TRIALS_DIR);
    let got: Vec<_> = errors
        .iter()
        .map(|e| (e.file.clone(), e.line, e.column.clone()))
        .collect();
    assert_eq!(
        got,
        [
            (
                trials.join("bad-a").join(CAPACITANCE_FILE),
                Some(5),
                Some("e3".to_owned())
            ),
            (trials.join("bad-b").join(META_FILE), None, None),
            (
                trials.join("bad-c").join(WEIGHT_FILE),
                Some(3),
                Some("t_s".to_owned())
            ),
        ]
    );
    let text = err.to_string();
    assert!(
        text.starts_with(&format!("3 bad trials in {}:\n  - ", trials.display())),
        "{text}"
    );
    assert_eq!(text.lines().count(), 4, "{text}");
    assert!(text.contains(&format!(
        "{}:5: column `e3`: not a number: \"abc\"",
        trials.join("bad-a").join(CAPACITANCE_FILE).display()
    )));

    // With the bad ones gone, the good ones load, sorted by id.
    for id in ["bad-a", "bad-b", "bad-c"] {
        fs::remove_dir_all(trials.join(id)).unwrap();
    }
    let ds = Dataset::load(root).unwrap();
    let ids: Vec<_> = ds.trials.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(ids, ["good-1", "good-2"]);
    assert_eq!(ds.substances(), ["oil", "water"]);
    assert_eq!(ds.trial("good-2").unwrap().len(), 4);
    assert!(ds.trial("bad-a").is_none());
}

#[test]
fn stray_file_in_trials_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    write_info(tmp.path());
    fs::create_dir_all(tmp.path().join(TRIALS_DIR)).unwrap();
    fs::write(tmp.path().join(TRIALS_DIR).join("README"), "x").unwrap();
    let err = Dataset::load(tmp.path()).unwrap_err();
    let errors = err.trial_errors();
    assert_eq!(errors.len(), 1);
    assert_eq!(errors[0].file, tmp.path().join(TRIALS_DIR).join("README"));
    assert!(errors[0].message.contains("not a trial directory"));
    assert!(err.to_string().starts_with("1 bad trial in "), "{err}");
}

#[test]
fn trial_error_display() {
    let e = TrialError::at("/d/c.csv", 5, Some("e3"), "not a number: \"abc\"");
    assert_eq!(
        e.to_string(),
        "/d/c.csv:5: column `e3`: not a number: \"abc\""
    );
    let e = TrialError::at("/d/c.csv", 5, None, "x");
    assert_eq!(e.to_string(), "/d/c.csv:5: x");
    let e = TrialError::file("/d/meta.json", "missing").with_column("substance");
    assert_eq!(e.to_string(), "/d/meta.json: column `substance`: missing");
    assert_eq!(TrialError::file("/d/m", "gone").to_string(), "/d/m: gone");
}

// ---------------------------------------------------------------------------------------------
// Trial helpers

fn simple_trial(id: &str, rows: usize) -> Trial {
    Trial {
        id: id.to_owned(),
        meta: TrialMeta::new("water", "pp"),
        capacitance: Capacitance::new(
            (0..rows).map(|i| i as f64 / 100.0).collect(),
            (0..rows).map(|i| [i as f32; ELECTRODES]).collect(),
        ),
        weight: None,
        arm: None,
    }
}

#[test]
fn weight_at_interpolates_and_clamps() {
    let mut t = simple_trial("w", 3);
    assert_eq!(t.weight_at(1.0), None);
    t.weight = Some(WeightSeries::new(
        vec![1.0, 2.0, 4.0],
        vec![10.0, 20.0, 0.0],
    ));
    assert_eq!(t.weight_at(1.0), Some(10.0));
    assert_eq!(t.weight_at(1.5), Some(15.0));
    assert_eq!(t.weight_at(2.0), Some(20.0));
    assert_eq!(t.weight_at(3.0), Some(10.0));
    assert_eq!(t.weight_at(3.5), Some(5.0));
    assert_eq!(t.weight_at(-100.0), Some(10.0));
    assert_eq!(t.weight_at(100.0), Some(0.0));
    assert_eq!(t.weight_at(f64::NAN), None);
    t.weight = Some(WeightSeries::default());
    assert_eq!(t.weight_at(1.0), None);
}

#[test]
fn duration_is_last_minus_first_sample() {
    let t = simple_trial("d", 2000);
    assert!((t.duration_s() - 19.99).abs() < 1e-12);
    assert_eq!(simple_trial("d", 1).duration_s(), 0.0);
}

// ---------------------------------------------------------------------------------------------
// Writers

#[track_caller]
fn assert_invalid(result: Result<(), DatasetError>, file: &str, needle: &str) {
    match result {
        Err(DatasetError::Invalid { path, problem }) => {
            let message = problem.to_string();
            assert!(path.ends_with(file), "{path:?} should end with {file}");
            assert!(
                message.contains(needle),
                "{message:?} should contain {needle:?}"
            );
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn writer_refuses_what_the_reader_would_reject() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();

    let mut t = simple_trial("t", 3);
    t.capacitance.t_s[2] = 0.005;
    assert_invalid(
        t.write(dir),
        CAPACITANCE_FILE,
        "t_s[2] = 0.005 follows t_s[1] = 0.01",
    );

    let mut t = simple_trial("t", 3);
    t.capacitance.counts[1][4] = f32::NAN;
    assert_invalid(t.write(dir), CAPACITANCE_FILE, "counts[1][4]");
    // The writer refuses what the reader would (issue 15.2).
    for bad in [600.5, -5.0, 70000.0] {
        let mut t = simple_trial("t", 3);
        t.capacitance.counts[1][4] = bad;
        assert_invalid(t.write(dir), CAPACITANCE_FILE, "touchRead count");
    }

    assert_invalid(
        simple_trial("t", 0).write(dir),
        CAPACITANCE_FILE,
        "no samples",
    );

    let mut t = simple_trial("t", 3);
    t.capacitance.extra.push("e10", vec!["1".into(); 3]);
    assert_invalid(t.write(dir), CAPACITANCE_FILE, "`e10`");

    let mut t = simple_trial("t", 3);
    t.capacitance.extra.push("note", vec!["1".into(); 2]);
    assert_invalid(t.write(dir), CAPACITANCE_FILE, "2 values for 3 samples");

    let mut t = simple_trial("t", 3);
    t.weight = Some(WeightSeries::new(vec![0.0, 1.0], vec![1.0]));
    assert_invalid(
        t.write(dir),
        WEIGHT_FILE,
        "grams has 1 values but t_s has 2",
    );

    let mut t = simple_trial("t", 3);
    t.arm = Some(ArmSeries {
        t_s: vec![0.0, 1.0],
        angle_deg: vec![0.0, 1.0],
        phase: vec![],
        extra: ExtraColumns::default(),
    });
    assert_invalid(t.write(dir), ARM_FILE, "phase has 0 values");

    let mut t = simple_trial("t", 3);
    t.arm = Some(ArmSeries {
        t_s: vec![0.0],
        angle_deg: vec![0.0],
        phase: vec![None],
        extra: ExtraColumns {
            names: vec!["phase".into()],
            values: vec![vec![String::new()]],
        },
    });
    assert_invalid(t.write(dir), ARM_FILE, "`phase`");

    let mut t = simple_trial("t", 3);
    t.meta.extra.insert("fill_g".into(), 3.into());
    assert_invalid(t.write(dir), META_FILE, "extra key `fill_g`");

    let mut t = simple_trial("t", 3);
    t.meta.target_g = Some(f64::INFINITY);
    assert_invalid(t.write(dir), META_FILE, "`target_g` = inf");

    let mut t = simple_trial("t", 3);
    t.meta.container.clear();
    assert_invalid(t.write(dir), META_FILE, "`container` must not be empty");

    for id in ["", "../x", ".hidden", "a/b"] {
        match simple_trial(id, 3).write(dir) {
            Err(DatasetError::Invalid { .. }) => {}
            other => panic!("id {id:?}: expected Invalid, got {other:?}"),
        }
    }
    // Nothing was written by any of the refused writes.
    assert_eq!(fs::read_dir(dir).unwrap().count(), 0);
}

#[test]
fn trial_write_replaces_and_removes_stale_files() {
    let tmp = tempfile::tempdir().unwrap();
    let mut t = simple_trial("t", 3);
    t.weight = Some(WeightSeries::new(vec![0.0, 1.0], vec![1.0, 2.0]));
    t.write(tmp.path()).unwrap();
    assert_eq!(Trial::load(&tmp.path().join("t")).unwrap(), t);
    t.weight = None;
    t.meta.substance = "oil".into();
    t.write(tmp.path()).unwrap();
    let back = Trial::load(&tmp.path().join("t")).unwrap();
    assert_eq!(back, t);
    let names: Vec<_> = fs::read_dir(tmp.path().join("t"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}"); // meta.json and capacitance.csv, no temp files
}

#[test]
fn dataset_writer_never_overwrites_and_can_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("new").join("ds");
    let mut info = DatasetInfo::new(TrialKind::Grasp);
    info.extra.insert("operator".into(), "ab".into());

    let mut w = DatasetWriter::create(&root, &info).unwrap();
    w.write_trial(&simple_trial("a", 3)).unwrap();
    assert!(matches!(
        w.write_trial(&simple_trial("a", 4)),
        Err(DatasetError::AlreadyExists(p)) if p == root.join(TRIALS_DIR).join("a")
    ));
    assert!(matches!(
        DatasetWriter::create(&root, &info),
        Err(DatasetError::AlreadyExists(p)) if p == root.join(INFO_FILE)
    ));
    drop(w);

    // A leftover staging directory from a crash is invisible to the reader and replaced.
    trial_dir(&root, ".b.partial", &[(META_FILE, "{")]);
    let mut w = DatasetWriter::open_existing(&root).unwrap();
    assert_eq!(w.info(), &info);
    assert!(w.contains("a") && !w.contains("b"));
    w.write_trial(&simple_trial("b", 5)).unwrap();
    assert_eq!(w.trial_ids().collect::<Vec<_>>(), ["a", "b"]);
    assert!(!root.join(TRIALS_DIR).join(".b.partial").exists());
    assert!(matches!(
        w.write_trial(&simple_trial("a", 4)),
        Err(DatasetError::AlreadyExists(_))
    ));

    let ds = Dataset::load(&root).unwrap();
    assert_eq!(ds.info, info);
    assert_eq!(ds.trials, [simple_trial("a", 3), simple_trial("b", 5)]);

    assert!(matches!(
        DatasetWriter::open_existing(&tmp.path().join("nothing")),
        Err(DatasetError::BadInfo(_))
    ));
}

#[test]
fn dataset_write_refuses_duplicate_ids_and_bad_info() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset {
        root: PathBuf::new(),
        info: DatasetInfo::new(TrialKind::Pour),
        trials: vec![simple_trial("a", 2), simple_trial("a", 3)],
    };
    assert_invalid(ds.write(tmp.path()), "a", "two trials have this id");
    let mut ds = ds;
    ds.trials.pop();
    ds.info.extra.insert("format".into(), "x".into());
    assert_invalid(ds.write(tmp.path()), INFO_FILE, "extra key `format`");
    assert_eq!(fs::read_dir(tmp.path()).unwrap().count(), 0);
}
