//! PNG plotting: every plot kind writes a valid PNG of the requested size, degenerate data does
//! not panic, and unwritable paths give errors naming the path.
//!
//! Set `ROBOCAP_PLOT_DIR=/some/dir` to keep the images for a visual check.

use std::path::{Path, PathBuf};

use robocap::plot::{
    confusion_default_size, save_confusion_png, save_confusion_png_sized, save_grid_png, Histogram,
    LinePlot, Series, SeriesStyle,
};

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// Width and height from the IHDR chunk, after checking the signature.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 24, "{} is too short", path.display());
    assert_eq!(bytes[..8], PNG_SIGNATURE, "{} is not a PNG", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    (width, height)
}

/// Output directory: `ROBOCAP_PLOT_DIR` if set (kept), else a temporary directory.
struct OutDir {
    _tmp: Option<tempfile::TempDir>,
    path: PathBuf,
}

fn out_dir() -> OutDir {
    match std::env::var_os("ROBOCAP_PLOT_DIR") {
        Some(dir) => OutDir {
            _tmp: None,
            path: PathBuf::from(dir),
        },
        None => {
            let tmp = tempfile::tempdir().unwrap();
            OutDir {
                path: tmp.path().to_path_buf(),
                _tmp: Some(tmp),
            }
        }
    }
}

/// A pour trace in the style of the RoboCAP paper's Fig. 7: predicted and measured poured
/// weight over time approaching a target.
fn pour_plot() -> LinePlot {
    let measured: Vec<(f64, f64)> = (0..400)
        .map(|i| {
            let t = i as f64 * 0.025;
            (t, 150.0 * (1.0 - (-t / 2.5).exp()) + (t * 7.0).sin() * 1.5)
        })
        .collect();
    let predicted: Vec<(f64, f64)> = measured.iter().map(|&(t, w)| (t, w * 1.03 - 2.0)).collect();
    let stops: Vec<(f64, f64)> = [2.0, 4.0, 6.0, 8.0]
        .iter()
        .map(|&t| (t, 150.0 * (1.0 - (-t / 2.5f64).exp())))
        .collect();
    LinePlot::new(
        "Pour trace: water, 150 g target",
        "time [s]",
        "poured weight [g]",
    )
    .series(Series::line("scale (measured)", measured))
    .series(Series::dashed("PWP prediction", predicted))
    .series(Series::points("checkpoints", stops))
    .hline(150.0, "target 150 g")
    .hline(140.0, "stop threshold")
}

fn loss_plot(name: &str, scale: f64, log: bool) -> LinePlot {
    let train: Vec<f64> = (0..60)
        .map(|e| scale * (0.02 + (-(e as f64) / 12.0).exp()))
        .collect();
    let val: Vec<f64> = train.iter().map(|v| v * 1.15).collect();
    LinePlot::new(name, "epoch", "loss")
        .series(Series::from_ys("train", &train, SeriesStyle::Line))
        .series(Series::from_ys("validation", &val, SeriesStyle::DashedLine))
        .log_y(log)
}

#[test]
fn line_plot_writes_png_of_requested_size() {
    let dir = out_dir();
    let path = dir.path.join("pour_trace.png");
    pour_plot().save_png(&path).unwrap();
    assert_eq!(png_size(&path), (1000, 600));

    let path = dir.path.join("nested/deeper/loss_small.png");
    loss_plot("loss (log)", 3.0, true)
        .size(640, 400)
        .save_png(&path)
        .unwrap();
    assert_eq!(png_size(&path), (640, 400));
}

#[test]
fn grid_writes_png_of_requested_size() {
    let dir = out_dir();
    let path = dir.path.join("loss_grid.png");
    let plots = vec![
        loss_plot("total", 2.0, true),
        loss_plot("weight MSE", 0.5, false),
        loss_plot("material CE", 1.2, true),
        loss_plot("regulariser", 1e-4, false),
        loss_plot("learning rate", 3e-3, false),
    ];
    save_grid_png(&path, &plots, 3, (1500, 800)).unwrap();
    assert_eq!(png_size(&path), (1500, 800));

    // Zero columns and no plots are tolerated.
    let path = dir.path.join("grid_edge.png");
    save_grid_png(&path, &plots[..1], 0, (400, 300)).unwrap();
    assert_eq!(png_size(&path), (400, 300));
    save_grid_png(&path, &[], 2, (400, 300)).unwrap();
    assert_eq!(png_size(&path), (400, 300));
}

#[test]
fn histogram_writes_png_of_requested_size() {
    let dir = out_dir();
    // Latency-like: log-normal-ish body with a long tail.
    let samples: Vec<f64> = (0..20_000)
        .map(|i| {
            let u = (i as f64 + 0.5) / 20_000.0;
            let z = (u / (1.0 - u)).ln() * 0.35;
            180.0 * z.exp()
        })
        .collect();
    let bins = Histogram::bins_from_samples(&samples, 80);
    let path = dir.path.join("latency.png");
    Histogram::new("Inference latency", "latency [µs]", bins.clone())
        .marker(520.0, "p99")
        .marker(640.0, "p99.9")
        .marker(180.0, "median")
        .save_png(&path)
        .unwrap();
    assert_eq!(png_size(&path), (1000, 600));

    let mut small = Histogram::new("few bins", "x", vec![(0.0, 1.0, 3), (1.0, 2.0, 0)]);
    small.size = (500, 350);
    let path = dir.path.join("latency_small.png");
    small.save_png(&path).unwrap();
    assert_eq!(png_size(&path), (500, 350));
}

#[test]
fn confusion_matrix_writes_png() {
    let dir = out_dir();
    let labels: Vec<String> = ["water", "milk", "oil", "honey", "juice"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let counts = vec![
        vec![48, 2, 0, 0, 0],
        vec![3, 41, 0, 1, 5],
        vec![0, 0, 50, 0, 0],
        vec![0, 1, 4, 45, 0],
        vec![6, 2, 0, 0, 42],
    ];
    let path = dir.path.join("confusion.png");
    save_confusion_png(&path, "Material classification", &labels, &counts).unwrap();
    assert_eq!(png_size(&path), confusion_default_size(labels.len()));

    // Long labels and many classes in a small image: labels rotate, cells shrink.
    let labels: Vec<String> = (0..12).map(|i| format!("material number {i}")).collect();
    let counts: Vec<Vec<u64>> = (0..12)
        .map(|r| {
            (0..12)
                .map(|c| if r == c { 30 } else { (r + c) % 3 })
                .collect()
        })
        .collect();
    let path = dir.path.join("confusion_many.png");
    save_confusion_png_sized(&path, "Many classes", &labels, &counts, (800, 700)).unwrap();
    assert_eq!(png_size(&path), (800, 700));
}

#[test]
fn confusion_matrix_edge_cases() {
    let dir = out_dir();
    let path = dir.path.join("confusion_empty.png");
    save_confusion_png(&path, "nothing", &[], &[]).unwrap();
    assert!(png_size(&path).0 > 0);

    let labels = vec!["a".to_string(), "b".to_string()];
    let path = dir.path.join("confusion_zeros.png");
    save_confusion_png(&path, "zeros", &labels, &[vec![0, 0], vec![0, 0]]).unwrap();
    assert!(png_size(&path).0 > 0);

    let path = dir.path.join("confusion_bad.png");
    let err = save_confusion_png(&path, "bad", &labels, &[vec![1, 2]]).unwrap_err();
    assert!(err.to_string().contains("confusion_bad.png"), "{err:#}");
    assert!(!path.exists());
}

#[test]
fn degenerate_line_data_still_writes_png() {
    let dir = out_dir();
    let cases: Vec<(&str, LinePlot)> = vec![
        ("no_series", LinePlot::new("no series", "x", "y")),
        (
            "empty_series",
            LinePlot::new("empty series", "x", "y")
                .series(Series::line("a", vec![]))
                .series(Series::dashed("b", vec![])),
        ),
        (
            "nan_points",
            LinePlot::new("NaN and inf", "x", "y")
                .series(Series::line(
                    "a",
                    vec![
                        (0.0, 1.0),
                        (1.0, f64::NAN),
                        (f64::INFINITY, 2.0),
                        (2.0, 3.0),
                        (f64::NAN, f64::NAN),
                    ],
                ))
                .hline(f64::NAN, "nan line"),
        ),
        (
            "all_nan",
            LinePlot::new("all NaN", "x", "y")
                .series(Series::points("a", vec![(f64::NAN, f64::NAN)])),
        ),
        (
            "single_point",
            LinePlot::new("single point", "x", "y").series(Series::line("a", vec![(3.0, 7.0)])),
        ),
        (
            "all_equal",
            LinePlot::new("all equal", "x", "y")
                .series(Series::line("a", vec![(1.0, 0.0), (1.0, 0.0), (1.0, 0.0)])),
        ),
        (
            "log_zeros",
            LinePlot::new("log with zeros", "x", "y")
                .series(Series::line(
                    "a",
                    vec![(0.0, 0.0), (1.0, -1.0), (2.0, 0.5), (3.0, 0.0)],
                ))
                .hline(0.0, "zero")
                .log_y(true),
        ),
        (
            "log_all_zero",
            LinePlot::new("log all zero", "x", "y")
                .series(Series::line("a", vec![(0.0, 0.0), (1.0, 0.0)]))
                .log_y(true),
        ),
        (
            "huge",
            LinePlot::new("huge values", "x", "y").series(Series::line(
                "a",
                vec![(0.0, 1e299), (1.0, -1e299), (2.0, f64::MAX)],
            )),
        ),
        (
            "tiny",
            LinePlot::new("tiny span", "x", "y")
                .series(Series::line("a", vec![(0.0, 1.0), (1.0, 1.0 + 1e-9)])),
        ),
    ];
    for (name, plot) in cases {
        let path = dir.path.join(format!("edge_{name}.png"));
        plot.save_png(&path)
            .unwrap_or_else(|e| panic!("{name}: {e:#}"));
        assert_eq!(png_size(&path), (1000, 600), "{name}");
    }

    let hist_cases = vec![
        ("hist_empty", Histogram::new("empty", "x", vec![])),
        (
            "hist_zero_counts",
            Histogram::new("zero counts", "x", vec![(0.0, 1.0, 0), (1.0, 2.0, 0)]),
        ),
        (
            "hist_bad_bins",
            Histogram::new(
                "bad bins",
                "x",
                vec![
                    (f64::NAN, 1.0, 5),
                    (2.0, 2.0, 3),
                    (3.0, 1.0, 2),
                    (0.0, 1.0, 1),
                ],
            )
            .marker(f64::INFINITY, "inf"),
        ),
    ];
    for (name, hist) in hist_cases {
        let path = dir.path.join(format!("edge_{name}.png"));
        hist.save_png(&path)
            .unwrap_or_else(|e| panic!("{name}: {e:#}"));
        assert_eq!(png_size(&path), (1000, 600), "{name}");
    }
}

#[test]
fn unwritable_paths_give_errors_naming_the_path() {
    let path = Path::new("/proc/forbidden/x.png");
    let err = pour_plot().save_png(path).unwrap_err();
    assert!(err.to_string().contains("/proc/forbidden/x.png"), "{err:#}");

    let err = save_grid_png(path, &[pour_plot()], 1, (400, 300)).unwrap_err();
    assert!(err.to_string().contains("/proc/forbidden/x.png"), "{err:#}");

    let err = Histogram::new("h", "x", vec![(0.0, 1.0, 1)])
        .save_png(path)
        .unwrap_err();
    assert!(err.to_string().contains("/proc/forbidden/x.png"), "{err:#}");

    let labels = vec!["a".to_string()];
    let err = save_confusion_png(path, "c", &labels, &[vec![1]]).unwrap_err();
    assert!(err.to_string().contains("/proc/forbidden/x.png"), "{err:#}");

    // A file standing where a directory should be.
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, b"not a directory").unwrap();
    let path = blocker.join("x.png");
    let err = pour_plot().save_png(&path).unwrap_err();
    assert!(
        err.to_string().contains(&*path.to_string_lossy()),
        "{err:#}"
    );
}

#[test]
fn zero_size_is_an_error() {
    let dir = out_dir();
    let path = dir.path.join("zero.png");
    let err = pour_plot().size(0, 100).save_png(&path).unwrap_err();
    assert!(err.to_string().contains("zero.png"), "{err:#}");
}
