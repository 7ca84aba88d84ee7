//! PNG plots: line plots (loss curves, pour traces), grids of line plots, latency histograms
//! and confusion matrices.
//!
//! Everything is rendered with plotters' bitmap backend. Text uses the system sans-serif font
//! found through fontconfig (DejaVu Sans on the lab machines); when no font can be loaded the
//! save functions return an error instead of panicking.
//!
//! Non-finite values (NaN, ±inf, and magnitudes above 1e300) are skipped everywhere, as are
//! non-positive values on logarithmic axes. Empty inputs still produce a (mostly blank) PNG.

use std::fs;
use std::ops::Range;
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Default image size of [`LinePlot`] and [`Histogram`].
pub const DEFAULT_SIZE: (u32, u32) = (1000, 600);

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

// ---------------------------------------------------------------------------------------------
// Public types
// ---------------------------------------------------------------------------------------------

/// How a [`Series`] is drawn. The colour comes from the series index (see [`LinePlot::series`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SeriesStyle {
    /// Solid line through the points in the given order.
    #[default]
    Line,
    /// Dashed line through the points in the given order.
    DashedLine,
    /// One filled marker per point, no connecting line.
    Points,
}

/// One named data series of a [`LinePlot`].
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Its legend entry.
    pub name: String,
    /// `(x, y)` in data units; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// Line, dashed line or markers.
    pub style: SeriesStyle,
}

impl Series {
    /// A series drawn in `style`.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>, style: SeriesStyle) -> Self {
        Self {
            name: name.into(),
            points,
            style,
        }
    }

    /// A solid line.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self::new(name, points, SeriesStyle::Line)
    }

    /// A dashed line.
    pub fn dashed(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self::new(name, points, SeriesStyle::DashedLine)
    }

    /// Markers only.
    pub fn points(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self::new(name, points, SeriesStyle::Points)
    }

    /// Series from y values at x = 0, 1, 2, … (e.g. a loss per epoch).
    pub fn from_ys(name: impl Into<String>, ys: &[f64], style: SeriesStyle) -> Self {
        let points = ys.iter().enumerate().map(|(i, &y)| (i as f64, y)).collect();
        Self::new(name, points, style)
    }
}

/// A horizontal reference line (e.g. a target weight), drawn thin grey dashed across the whole
/// plot with its label above the line at the right end.
#[derive(Debug, Clone, PartialEq)]
pub struct HLine {
    /// Where, in the y axis's data units.
    pub y: f64,
    /// The text drawn above its right end.
    pub label: String,
}

/// A 2-D line/scatter plot with optional horizontal reference lines and a log y axis.
///
/// With more than one series a legend is drawn on a white semi-transparent box in the upper-left
/// corner of the plotting area; when that would hide data (e.g. a loss curve starting high), it
/// moves to the corner hiding the least data (upper-right, lower-right, lower-left).
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    /// Drawn above the plotting area.
    pub title: String,
    /// The x axis's caption (with its unit, e.g. `time (s)`).
    pub x_label: String,
    /// The y axis's caption (with its unit).
    pub y_label: String,
    /// Drawn in order; series `i` takes palette colour `i` (listed at [`LinePlot::series()`]).
    pub series: Vec<Series>,
    /// Horizontal reference lines.
    pub hlines: Vec<HLine>,
    /// Logarithmic y axis; non-positive y values (and reference lines) are then skipped.
    pub log_y: bool,
    /// Image size in pixels (width, height); ignored when the plot is a panel of
    /// [`save_grid_png`].
    pub size: (u32, u32),
}

impl LinePlot {
    /// An empty plot of size [`DEFAULT_SIZE`] (1000x600).
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            hlines: Vec::new(),
            log_y: false,
            size: DEFAULT_SIZE,
        }
    }

    /// Adds a series; its colour is the palette entry of its index (series 0 is blue, 1 orange,
    /// 2 green, 3 vermillion, 4 purple, 5 sky blue, 6 black, 7 yellow, then repeating).
    pub fn series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// Adds a horizontal reference line.
    pub fn hline(mut self, y: f64, label: impl Into<String>) -> Self {
        self.hlines.push(HLine {
            y,
            label: label.into(),
        });
        self
    }

    /// Logarithmic y axis; non-positive y values (and reference lines) are then skipped.
    pub fn log_y(mut self, on: bool) -> Self {
        self.log_y = on;
        self
    }

    /// Image size in pixels (width, height).
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.size = (width, height);
        self
    }

    /// Writes the plot as a PNG, creating parent directories; errors name the path.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        render_png(path, self.size, |root| draw_line_plot(root, self))
    }
}

/// Several line plots in a grid in one PNG (e.g. the loss terms of training, one panel each).
///
/// Panels fill rows left to right; `columns` is clamped to `1..=plots.len()`. Each panel keeps its
/// own title, labels, series, reference lines and `log_y`; the panels' `size` is ignored.
pub fn save_grid_png(
    path: &Path,
    plots: &[LinePlot],
    columns: usize,
    size: (u32, u32),
) -> Result<()> {
    render_png(path, size, |root| {
        if plots.is_empty() {
            return Ok(());
        }
        let columns = columns.clamp(1, plots.len());
        let rows = plots.len().div_ceil(columns);
        let panels = root.split_evenly((rows, columns));
        for (plot, panel) in plots.iter().zip(panels.iter()) {
            draw_line_plot(panel, plot)?;
        }
        Ok(())
    })
}

/// Histogram with a log-scaled count axis, for latency distributions.
///
/// `bins` are `(lower, upper, count)`; bins with zero count or a non-finite/empty interval are
/// not drawn. `markers` are vertical dashed lines with a label (e.g. p99, p99.9).
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    /// Drawn above the plotting area.
    pub title: String,
    /// The x axis's caption (with its unit, e.g. `latency (us)`).
    pub x_label: String,
    /// `(lower, upper, count)` per bin, bounds in the x axis's units.
    pub bins: Vec<(f64, f64, u64)>,
    /// `(x, label)` of each vertical dashed marker line.
    pub markers: Vec<(f64, String)>,
    /// Image size in pixels (width, height).
    pub size: (u32, u32),
}

impl Histogram {
    /// A histogram without markers of size [`DEFAULT_SIZE`] (1000x600).
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        bins: Vec<(f64, f64, u64)>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            bins,
            markers: Vec::new(),
            size: DEFAULT_SIZE,
        }
    }

    /// Adds a vertical marker line with a label.
    pub fn marker(mut self, x: f64, label: impl Into<String>) -> Self {
        self.markers.push((x, label.into()));
        self
    }

    /// Equal-width bins spanning the finite samples: `n_bins` (at least 1) bins from the minimum
    /// to the maximum sample; the last bin includes the maximum. Empty when no sample is finite.
    pub fn bins_from_samples(samples: &[f64], n_bins: usize) -> Vec<(f64, f64, u64)> {
        let Some((lo, hi)) = finite_bounds(samples.iter().copied()) else {
            return Vec::new();
        };
        let n = n_bins.max(1);
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            (lo - 0.5, hi + 0.5)
        };
        let width = (hi - lo) / n as f64;
        let mut counts = vec![0u64; n];
        for &v in samples.iter().filter(|v| is_drawable(**v)) {
            let i = (((v - lo) / width) as usize).min(n - 1);
            counts[i] += 1;
        }
        counts
            .into_iter()
            .enumerate()
            .map(|(i, c)| (lo + i as f64 * width, lo + (i + 1) as f64 * width, c))
            .collect()
    }

    /// Writes the histogram as a PNG, creating parent directories; errors name the path.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        render_png(path, self.size, |root| draw_histogram(root, self))
    }
}

/// Confusion matrix heat map of the default size for `labels.len()` classes (see
/// [`confusion_default_size`]); see [`save_confusion_png_sized`].
pub fn save_confusion_png(
    path: &Path,
    title: &str,
    labels: &[String],
    counts: &[Vec<u64>],
) -> Result<()> {
    let size = confusion_default_size(labels.len());
    save_confusion_png_sized(path, title, labels, counts, size)
}

/// Confusion matrix heat map: rows = true class, columns = predicted class, cell text shows the
/// count (and the row percentage when the cell is large enough), cell colour the row-normalised
/// fraction; the title gets the overall accuracy appended.
///
/// `counts[true][predicted]` must be a `labels.len()` x `labels.len()` matrix, otherwise an error
/// is returned before anything is written.
pub fn save_confusion_png_sized(
    path: &Path,
    title: &str,
    labels: &[String],
    counts: &[Vec<u64>],
    size: (u32, u32),
) -> Result<()> {
    let n = labels.len();
    if counts.len() != n || counts.iter().any(|row| row.len() != n) {
        let shape: Vec<usize> = counts.iter().map(Vec::len).collect();
        bail!(
            "confusion matrix for {}: {n} labels need {n}x{n} counts, got rows of lengths {shape:?}",
            path.display()
        );
    }
    render_png(path, size, |root| {
        draw_confusion(root, title, labels, counts)
    })
}

/// Image size used by [`save_confusion_png`] for `n` classes.
pub fn confusion_default_size(n: usize) -> (u32, u32) {
    let grid = (n as u32 * 90).clamp(360, 1100);
    (grid + 360, grid + 220)
}

// ---------------------------------------------------------------------------------------------
// Shared helpers: output, fonts, palette, ranges, axes
// ---------------------------------------------------------------------------------------------

/// Creates the parent directories, checks the font, draws with `draw` and writes the PNG:
/// under a temporary name beside it ([`crate::output::temp_path`], with `.png` kept so the
/// encoder knows the format), renamed into place only once complete, so that a failed plot
/// leaves the old file (or none), never half an image.
fn render_png(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> Result<()>) -> Result<()> {
    let tmp = {
        let t = crate::output::temp_path(path);
        let name = t.file_name().map(|n| n.to_string_lossy().into_owned());
        t.with_file_name(format!("{}.png", name.unwrap_or_default()))
    };
    let result = (|| {
        if size.0 == 0 || size.1 == 0 {
            bail!("image size must be non-zero, got {}x{}", size.0, size.1);
        }
        check_font()?;
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent)
                .with_context(|| format!("cannot create directory {}", parent.display()))?;
        }
        {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            root.fill(&WHITE).map_err(draw_err)?;
            draw(&root)?;
            root.present().map_err(draw_err)?;
        }
        fs::rename(&tmp, path).map_err(anyhow::Error::new)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.with_context(|| format!("failed to write plot {}", path.display()))
}

fn draw_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

/// Loads the sans-serif font once per thread (plotters caches it) so a missing font shows up
/// as a clear error before anything is drawn.
fn check_font() -> Result<()> {
    text_style(16.0)
        .font
        .box_size("Ag")
        .map(|_| ())
        .map_err(|e| {
            anyhow!(
                "cannot load a sans-serif font through fontconfig for plot text \
             (install a TrueType font such as fonts-dejavu-core): {e}"
            )
        })
}

fn text_style(size: f64) -> TextStyle<'static> {
    TextStyle::from((FontFamily::SansSerif, size).into_font()).color(&BLACK)
}

/// Font sizes (in pixels) scaled to the drawing area, with readable minimums.
struct Fonts {
    title: f64,
    label: f64,
    tick: f64,
    legend: f64,
    scale: f64,
}

impl Fonts {
    fn for_area((w, h): (u32, u32)) -> Self {
        // Text shrinks more slowly than the image so small grid panels stay readable.
        let raw = (w as f64 / 1000.0).min(h as f64 / 600.0).clamp(0.25, 4.0);
        let scale = raw.powf(0.6);
        Self {
            title: (24.0 * scale).max(16.0),
            label: (18.0 * scale).max(14.0),
            tick: (15.0 * scale).max(12.0),
            legend: (15.0 * scale).max(12.0),
            scale,
        }
    }

    /// A length in pixels scaled like the fonts, at least 1.
    fn px(&self, base: f64) -> u32 {
        (base * self.scale).round().max(1.0) as u32
    }
}

/// Okabe–Ito colour-blind-friendly palette.
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(230, 159, 0),   // orange
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
    RGBColor(240, 228, 66),  // yellow
];

fn palette_color(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

/// Palette indices for histogram marker lines (the bars are sky blue): vermillion, purple,
/// black, orange, green, blue.
const MARKER_COLORS: [usize; 6] = [3, 4, 6, 1, 2, 0];

const GRID_COLOR: RGBColor = RGBColor(225, 225, 225);
const REFERENCE_COLOR: RGBColor = RGBColor(120, 120, 120);

/// Finite, not absurdly large values (larger ones would overflow range arithmetic).
fn is_drawable(v: f64) -> bool {
    v.is_finite() && v.abs() <= 1e300
}

/// Minimum and maximum of the drawable values, `None` when there are none.
fn finite_bounds(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| is_drawable(*v))
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Linear axis range with a 5% margin on each side; (0, 1) without data, ±5% (or ±0.5 around
/// zero) when all values are equal.
fn padded_range(bounds: Option<(f64, f64)>) -> (f64, f64) {
    match bounds {
        None => (0.0, 1.0),
        Some((lo, hi)) => {
            let span = hi - lo;
            let magnitude = lo.abs().max(hi.abs());
            if span <= magnitude * 1e-12 {
                let pad = if magnitude > 0.0 {
                    magnitude * 0.05
                } else {
                    0.5
                };
                (lo - pad, hi + pad)
            } else {
                (lo - span * 0.05, hi + span * 0.05)
            }
        }
    }
}

/// Logarithmic axis range over the positive values with a 5% margin in log space; (1, 10)
/// without data, a factor ~3 either side when all values are equal.
fn log_range(bounds: Option<(f64, f64)>) -> (f64, f64) {
    match bounds {
        None => (1.0, 10.0),
        Some((lo, hi)) => {
            let (l, h) = (lo.log10(), hi.log10());
            let (l, h) = if h - l < 1e-9 {
                (l - 0.5, h + 0.5)
            } else {
                let pad = (h - l) * 0.05;
                (l - pad, h + pad)
            };
            (10f64.powf(l), 10f64.powf(h))
        }
    }
}

/// A plotters coordinate axis over f64 that is either linear or base-10 logarithmic, with tick
/// positions and labels that stay readable for any range (plotters' own log axis has no ticks
/// when the range spans less than one decade).
#[derive(Debug, Clone, Copy)]
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
    /// Only whole-number ticks (counts).
    integer: bool,
}

impl Axis {
    fn linear((lo, hi): (f64, f64)) -> Self {
        Self {
            lo,
            hi,
            log: false,
            integer: false,
        }
    }

    fn log((lo, hi): (f64, f64)) -> Self {
        Self {
            lo,
            hi,
            log: true,
            integer: false,
        }
    }

    fn integer_ticks(self) -> Self {
        Self {
            integer: true,
            ..self
        }
    }

    /// Position of `v` along the axis, 0 at `lo` and 1 at `hi`.
    fn fraction(&self, v: f64) -> f64 {
        if self.log {
            let v = v.max(self.lo * 1e-6);
            (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        }
    }

    fn ticks(&self, max_points: usize) -> Vec<f64> {
        let mut ticks = if self.log {
            // Counts below 1 need no ticks; starting at 1 keeps narrow count ranges labelled.
            let lo = if self.integer && self.hi > 1.0 {
                self.lo.max(1.0)
            } else {
                self.lo
            };
            log_ticks(lo, self.hi, max_points)
        } else {
            RangedCoordf64::from(self.lo..self.hi).key_points(max_points)
        };
        if self.integer {
            ticks.retain(|v| (v - v.round()).abs() < 1e-9);
        }
        ticks
    }

    fn label(&self, v: f64) -> String {
        if self.log {
            significant_label(v)
        } else {
            linear_label(v, self.lo, self.hi)
        }
    }

    /// Width in pixels of the widest tick label.
    fn max_label_width(&self, area: &Area, style: &TextStyle) -> Result<u32> {
        let mut width = 0;
        for v in self.ticks(12) {
            let (w, _) = area
                .estimate_text_size(&self.label(v), style)
                .map_err(draw_err)?;
            width = width.max(w);
        }
        Ok(width)
    }
}

impl Ranged for Axis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let length = (limit.1 - limit.0) as f64;
        let pixel = limit.0 as f64 + self.fraction(*value) * length;
        // `as` maps NaN to 0; the clamp keeps far-away values from overflowing.
        pixel.clamp(-1e6, 1e6).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        self.ticks(hint.max_num_points())
    }

    fn range(&self) -> Range<f64> {
        self.lo..self.hi
    }
}

/// Log-axis ticks: decades, else 1-2-5, else 1..9 per decade, else linear ticks; at most
/// `max_points` (thinned evenly).
fn log_ticks(lo: f64, hi: f64, max_points: usize) -> Vec<f64> {
    if max_points == 0 {
        return Vec::new();
    }
    let first = lo.log10().floor() as i32;
    let last = hi.log10().ceil() as i32;
    let mantissa_sets: [&[f64]; 3] = [
        &[1.0],
        &[1.0, 2.0, 5.0],
        &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
    ];
    for mantissas in mantissa_sets {
        let ticks: Vec<f64> = (first..=last)
            .flat_map(|e| mantissas.iter().map(move |m| m * 10f64.powi(e)))
            .filter(|&v| v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9))
            .collect();
        if ticks.len() >= 3 || (mantissas.len() == 9 && ticks.len() >= 2) {
            let step = ticks.len().div_ceil(max_points);
            return ticks.into_iter().step_by(step).collect();
        }
    }
    RangedCoordf64::from(lo..hi).key_points(max_points)
}

/// Tick label on a linear axis: as many decimals as the tick spacing needs, scientific notation
/// for very large or very small magnitudes.
fn linear_label(v: f64, lo: f64, hi: f64) -> String {
    let span = (hi - lo).abs();
    if v.abs() <= span * 1e-9 {
        return "0".to_string();
    }
    let step = span / 10.0;
    let magnitude = lo.abs().max(hi.abs());
    if !(1e-3..1e6).contains(&magnitude) {
        let digits = (magnitude / step).log10().ceil().clamp(1.0, 6.0) as usize;
        return scientific(v, digits);
    }
    let decimals = (1.0 - step.log10().floor()).clamp(0.0, 12.0) as usize;
    trim_zeros(format!("{v:.decimals$}"))
}

/// Label with about three significant digits (log axes, marker values).
fn significant_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".to_string()
    } else if !(1e-3..1e5).contains(&a) {
        scientific(v, 2)
    } else {
        let decimals = (2.0 - a.log10().floor()).max(0.0) as usize;
        trim_zeros(format!("{v:.decimals$}"))
    }
}

/// `1.5e-4` style: mantissa with at most `digits` decimals, trailing zeros removed.
fn scientific(v: f64, digits: usize) -> String {
    let s = format!("{v:.digits$e}");
    match s.split_once('e') {
        Some((mantissa, exponent)) => format!("{}e{exponent}", trim_zeros(mantissa.to_string())),
        None => s,
    }
}

fn trim_zeros(mut s: String) -> String {
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" {
        s = "0".to_string();
    }
    s
}

/// A chart with the usual layout (caption, axis labels sized to the tick labels) and a light
/// grid mesh with formatted tick labels.
fn build_chart<'a, 'b>(
    area: &'a Area<'b>,
    fonts: &Fonts,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_axis: Axis,
    y_axis: Axis,
) -> Result<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<Axis, Axis>>> {
    let tick_style = text_style(fonts.tick);
    let y_tick_width = y_axis.max_label_width(area, &tick_style)?;
    let label_pad = fonts.px(12.0);
    let x_area = fonts.tick + fonts.label + 2.0 * label_pad as f64;
    let y_area = y_tick_width as f64 + fonts.label + 2.5 * label_pad as f64;

    let mut builder = ChartBuilder::on(area);
    builder
        .margin(fonts.px(12.0))
        .margin_right(fonts.px(24.0))
        .x_label_area_size(x_area.round() as u32)
        .y_label_area_size(y_area.round() as u32);
    if !title.is_empty() {
        builder.caption(title, text_style(fonts.title));
    }
    let mut chart = builder
        .build_cartesian_2d(x_axis, y_axis)
        .map_err(draw_err)?;

    let x_fmt = |v: &f64| x_axis.label(*v);
    let y_fmt = |v: &f64| y_axis.label(*v);
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_labels(8)
        .y_labels(8)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(tick_style)
        .axis_desc_style(text_style(fonts.label))
        .bold_line_style(GRID_COLOR)
        .light_line_style(TRANSPARENT)
        .axis_style(BLACK.mix(0.8))
        .draw()
        .map_err(draw_err)?;
    Ok(chart)
}

// ---------------------------------------------------------------------------------------------
// Line plot
// ---------------------------------------------------------------------------------------------

fn draw_line_plot(area: &Area, plot: &LinePlot) -> Result<()> {
    let fonts = Fonts::for_area(area.dim_in_pixel());
    let keep = |&(x, y): &(f64, f64)| is_drawable(x) && is_drawable(y) && (!plot.log_y || y > 0.0);
    let series_points: Vec<Vec<(f64, f64)>> = plot
        .series
        .iter()
        .map(|s| s.points.iter().copied().filter(keep).collect())
        .collect();
    let hlines: Vec<&HLine> = plot
        .hlines
        .iter()
        .filter(|h| is_drawable(h.y) && (!plot.log_y || h.y > 0.0))
        .collect();

    let all_points = series_points.iter().flatten();
    let x_axis = Axis::linear(padded_range(finite_bounds(all_points.clone().map(|p| p.0))));
    let ys = all_points.map(|p| p.1).chain(hlines.iter().map(|h| h.y));
    let y_axis = if plot.log_y {
        Axis::log(log_range(finite_bounds(ys)))
    } else {
        Axis::linear(padded_range(finite_bounds(ys)))
    };

    let mut chart = build_chart(
        area,
        &fonts,
        &plot.title,
        &plot.x_label,
        &plot.y_label,
        x_axis,
        y_axis,
    )?;

    // Reference lines first so the data is drawn over them.
    let reference_style = REFERENCE_COLOR.stroke_width(1);
    let reference_font = text_style(fonts.tick).color(&REFERENCE_COLOR);
    for h in hlines {
        let ends = [(x_axis.lo, h.y), (x_axis.hi, h.y)];
        chart
            .draw_series(DashedLineSeries::new(ends, 6, 4, reference_style))
            .map_err(draw_err)?;
        let label = EmptyElement::at((x_axis.hi, h.y))
            + Text::new(
                h.label.clone(),
                (-(fonts.px(6.0) as i32), -(fonts.px(3.0) as i32)),
                reference_font.pos(Pos::new(HPos::Right, VPos::Bottom)),
            );
        chart.plotting_area().draw(&label).map_err(draw_err)?;
    }

    let with_legend = plot.series.len() > 1;
    let stroke = fonts.px(2.0).max(2);
    let radius = fonts.px(3.0) as i32;
    let dash = (fonts.px(8.0), fonts.px(5.0));
    for (i, (series, points)) in plot.series.iter().zip(series_points).enumerate() {
        let color = palette_color(i);
        let line_style = color.stroke_width(stroke);
        let single = points.len() == 1;
        let anno = match series.style {
            SeriesStyle::Line | SeriesStyle::DashedLine if single => chart.draw_series(
                points
                    .iter()
                    .map(|&p| Circle::new(p, radius, color.filled())),
            ),
            SeriesStyle::Line => chart.draw_series(LineSeries::new(points, line_style)),
            SeriesStyle::DashedLine => {
                chart.draw_series(DashedLineSeries::new(points, dash.0, dash.1, line_style))
            }
            SeriesStyle::Points => chart.draw_series(
                points
                    .iter()
                    .map(|&p| Circle::new(p, radius, color.filled())),
            ),
        }
        .map_err(draw_err)?;
        if with_legend {
            let len = fonts.px(24.0) as i32;
            anno.label(series.name.clone());
            match series.style {
                SeriesStyle::Line => anno
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + len, y)], line_style)),
                SeriesStyle::DashedLine => anno.legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + len, y)], 6, 4, line_style)
                }),
                SeriesStyle::Points => {
                    anno.legend(move |(x, y)| Circle::new((x + len / 2, y), radius, color.filled()))
                }
            };
        }
    }

    if with_legend {
        let margin = fonts.px(10.0);
        let glyph_area = fonts.px(30.0);
        let legend_font = text_style(fonts.legend);
        let mut text = MultiLineText::<_, &str>::new((0, 0), &legend_font);
        for s in &plot.series {
            text.push_line(s.name.as_str());
        }
        let (text_w, text_h) = text.estimate_dimension().map_err(draw_err)?;
        let legend_size = (
            text_w + (glyph_area + 2 * margin) as i32,
            text_h + 2 * margin as i32,
        );
        let position = legend_position(
            chart.plotting_area().dim_in_pixel(),
            legend_size,
            &coverage_samples(plot, &x_axis, &y_axis),
        );
        chart
            .configure_series_labels()
            .position(position)
            .margin(margin)
            .legend_area_size(glyph_area)
            .label_font(legend_font)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(draw_err)?;
    }
    Ok(())
}

/// Where the data of a line plot lies, as axis fractions (0..1, y upwards): the points, a few
/// interpolated points per line segment, and the reference lines.
fn coverage_samples(plot: &LinePlot, x_axis: &Axis, y_axis: &Axis) -> Vec<(f64, f64)> {
    let keep = |&(x, y): &(f64, f64)| is_drawable(x) && is_drawable(y) && (!plot.log_y || y > 0.0);
    let to_fraction = |(x, y): (f64, f64)| (x_axis.fraction(x), y_axis.fraction(y));
    let mut samples = Vec::new();
    for s in &plot.series {
        let points: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(keep)
            .map(to_fraction)
            .collect();
        samples.extend_from_slice(&points);
        if s.style != SeriesStyle::Points {
            for pair in points.windows(2) {
                let ((x0, y0), (x1, y1)) = (pair[0], pair[1]);
                samples.extend((1..8).map(|k| {
                    let t = k as f64 / 8.0;
                    (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t)
                }));
            }
        }
    }
    for h in plot
        .hlines
        .iter()
        .filter(|h| is_drawable(h.y) && (!plot.log_y || h.y > 0.0))
    {
        let fy = y_axis.fraction(h.y);
        samples.extend((0..=20).map(|k| (k as f64 / 20.0, fy)));
    }
    samples
}

/// The legend goes in the upper-left unless it would hide data there; then into the corner
/// hiding the fewest samples (ties keep the order upper-left, upper-right, lower-right,
/// lower-left).
fn legend_position(
    (plot_w, plot_h): (u32, u32),
    (legend_w, legend_h): (i32, i32),
    samples: &[(f64, f64)],
) -> SeriesLabelPosition {
    // plotters places the legend 5 px from the plotting area's edges.
    let w = ((legend_w + 10) as f64 / plot_w.max(1) as f64).min(1.0);
    let h = ((legend_h + 10) as f64 / plot_h.max(1) as f64).min(1.0);
    let corners = [
        (SeriesLabelPosition::UpperLeft, 0.0, 1.0 - h),
        (SeriesLabelPosition::UpperRight, 1.0 - w, 1.0 - h),
        (SeriesLabelPosition::LowerRight, 1.0 - w, 0.0),
        (SeriesLabelPosition::LowerLeft, 0.0, 0.0),
    ];
    let covered = |x0: f64, y0: f64| {
        samples
            .iter()
            .filter(|&&(x, y)| x >= x0 && x <= x0 + w && y >= y0 && y <= y0 + h)
            .count()
    };
    let mut best = (SeriesLabelPosition::UpperLeft, usize::MAX);
    for (position, x0, y0) in corners {
        let n = covered(x0, y0);
        if n == 0 {
            return position;
        }
        if n < best.1 {
            best = (position, n);
        }
    }
    best.0
}

// ---------------------------------------------------------------------------------------------
// Histogram
// ---------------------------------------------------------------------------------------------

fn draw_histogram(area: &Area, hist: &Histogram) -> Result<()> {
    let fonts = Fonts::for_area(area.dim_in_pixel());
    let bins: Vec<(f64, f64, u64)> = hist
        .bins
        .iter()
        .copied()
        .filter(|&(lo, hi, _)| is_drawable(lo) && is_drawable(hi) && hi > lo)
        .collect();
    let markers: Vec<&(f64, String)> = hist.markers.iter().filter(|m| is_drawable(m.0)).collect();

    let xs = bins
        .iter()
        .flat_map(|&(lo, hi, _)| [lo, hi])
        .chain(markers.iter().map(|m| m.0));
    let x_axis = Axis::linear(padded_range(finite_bounds(xs)));
    // Counts of 1 sit half a decade above the floor; the head room above the highest bar
    // leaves space for the marker labels.
    let floor = 0.5;
    let max_count = bins.iter().map(|b| b.2).max().unwrap_or(0);
    let top = if max_count == 0 {
        10.0
    } else {
        let decades = (max_count as f64 / floor).log10();
        max_count as f64 * 10f64.powf(0.15 * decades.max(0.5))
    };
    let y_axis = Axis::log((floor, top)).integer_ticks();

    let mut chart = build_chart(
        area,
        &fonts,
        &hist.title,
        &hist.x_label,
        "count",
        x_axis,
        y_axis,
    )?;

    let fill = PALETTE[5];
    let (plot_w, _) = chart.plotting_area().dim_in_pixel();
    let mean_bin_px = if bins.is_empty() {
        0.0
    } else {
        let covered: f64 = bins.iter().map(|b| b.1 - b.0).sum();
        covered / (x_axis.hi - x_axis.lo) * plot_w as f64 / bins.len() as f64
    };
    let bars = bins.iter().filter(|b| b.2 > 0);
    chart
        .draw_series(
            bars.clone()
                .map(|&(lo, hi, c)| Rectangle::new([(lo, floor), (hi, c as f64)], fill.filled())),
        )
        .map_err(draw_err)?;
    if mean_bin_px >= 5.0 {
        let outline = PALETTE[0].stroke_width(1);
        chart
            .draw_series(
                bars.map(|&(lo, hi, c)| Rectangle::new([(lo, floor), (hi, c as f64)], outline)),
            )
            .map_err(draw_err)?;
    }

    // Lines first, then the labels on a white box so lines never cross the text. Labels are
    // staggered downwards (in x order) so close markers do not overlap, and go on the left of
    // their line in the right quarter of the plot.
    let mut markers = markers;
    markers.sort_by(|a, b| a.0.total_cmp(&b.0));
    let marker_color = |i: usize| PALETTE[MARKER_COLORS[i % MARKER_COLORS.len()]];
    for (i, (x, _)) in markers.iter().enumerate() {
        let line = [(*x, floor), (*x, top)];
        let style = marker_color(i).stroke_width(fonts.px(2.0).max(2));
        chart
            .draw_series(DashedLineSeries::new(
                line,
                fonts.px(7.0),
                fonts.px(4.0),
                style,
            ))
            .map_err(draw_err)?;
    }
    let label_font = text_style(fonts.tick);
    let gap = fonts.px(5.0) as i32;
    let line_height = (fonts.tick * 1.4).round() as i32;
    for (i, (x, label)) in markers.iter().enumerate() {
        let color = marker_color(i);
        let text = format!("{label} = {}", significant_label(*x));
        let (text_w, text_h) = area
            .estimate_text_size(&text, &label_font)
            .map_err(draw_err)?;
        let (text_w, text_h) = (text_w as i32, text_h as i32);
        let left = if x_axis.fraction(*x) > 0.75 {
            -gap - text_w
        } else {
            gap
        };
        let y = gap + i as i32 * line_height;
        let background = Rectangle::new(
            [(left - 2, y - 1), (left + text_w + 2, y + text_h + 2)],
            WHITE.filled(),
        );
        let element = EmptyElement::at((*x, top))
            + background
            + Text::new(
                text,
                (left, y),
                label_font
                    .color(&color)
                    .pos(Pos::new(HPos::Left, VPos::Top)),
            );
        chart.plotting_area().draw(&element).map_err(draw_err)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Confusion matrix
// ---------------------------------------------------------------------------------------------

/// Sequential white-to-blue colour map (ColorBrewer "Blues"), readable in greyscale.
fn heat_color(fraction: f64) -> RGBColor {
    const STOPS: [(f64, (f64, f64, f64)); 3] = [
        (0.0, (247.0, 251.0, 255.0)),
        (0.5, (107.0, 174.0, 214.0)),
        (1.0, (8.0, 48.0, 107.0)),
    ];
    let t = if fraction.is_finite() {
        fraction.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (lo, hi) = if t <= 0.5 {
        (STOPS[0], STOPS[1])
    } else {
        (STOPS[1], STOPS[2])
    };
    let u = (t - lo.0) / (hi.0 - lo.0);
    let mix = |a: f64, b: f64| (a + (b - a) * u).round() as u8;
    RGBColor(
        mix(lo.1 .0, hi.1 .0),
        mix(lo.1 .1, hi.1 .1),
        mix(lo.1 .2, hi.1 .2),
    )
}

fn draw_confusion(root: &Area, title: &str, labels: &[String], counts: &[Vec<u64>]) -> Result<()> {
    let (w, h) = root.dim_in_pixel();
    let (w, h) = (w as i32, h as i32);
    let fonts = Fonts::for_area((w as u32, h as u32));
    let n = labels.len();
    let pad = fonts.px(14.0) as i32;
    let text_w = |s: &str, style: &TextStyle| -> Result<i32> {
        Ok(root.estimate_text_size(s, style).map_err(draw_err)?.0 as i32)
    };

    let total: u64 = counts.iter().flatten().sum();
    let correct: u64 = (0..n).map(|i| counts[i][i]).sum();
    let heading = if total > 0 {
        let accuracy = 100.0 * correct as f64 / total as f64;
        format!("{title} (accuracy {accuracy:.1}%, {correct}/{total})")
    } else {
        format!("{title} (no samples)")
    };
    let heading = heading.trim_start().to_string();
    let title_style = text_style(fonts.title).pos(Pos::new(HPos::Center, VPos::Top));
    root.draw(&Text::new(heading, (w / 2, pad), title_style))
        .map_err(draw_err)?;
    if n == 0 {
        return Ok(());
    }

    // Layout: [pad | "true class" | pad | row labels | pad | grid | 2 pad | colour bar | ticks].
    let axis_style = text_style(fonts.label);
    let axis_h = fonts.label.round() as i32;
    // Class labels as large as the axis labels unless the cells are small.
    let estimated_cell = (w.min(h) as f64 * 0.6 / n as f64).max(1.0);
    let label_size = fonts.label.min(estimated_cell * 0.4).max(10.0);
    let label_style = text_style(label_size);
    let label_h = label_size.round() as i32;
    let mut label_w = 0;
    for l in labels {
        label_w = label_w.max(text_w(l, &label_style)?);
    }
    let bar_w = fonts.px(18.0) as i32;
    let bar_tick_style = text_style(fonts.tick);
    let bar_ticks_w = text_w("100%", &bar_tick_style)?;
    let top = pad + fonts.title.round() as i32 + 2 * pad;
    let left = pad + axis_h + pad + label_w + pad;
    let right = 2 * pad + bar_w + pad / 2 + bar_ticks_w + pad;
    let grid_for = |bottom: i32| ((w - left - right).min(h - top - bottom) / n as i32).max(1);
    let mut bottom = pad + label_h + pad + axis_h + pad;
    let mut cell = grid_for(bottom);
    let rotate = label_w > cell - pad / 2;
    if rotate {
        bottom = pad + label_w + pad + axis_h + pad;
        cell = grid_for(bottom);
    }
    let grid = cell * n as i32;
    let x0 = left + ((w - left - right) - grid).max(0) / 2;
    let y0 = top;

    // Cells.
    let count_size = (cell as f64 * 0.3).clamp(9.0, 30.0 * fonts.scale.max(1.0));
    let show_percent = cell as f64 >= 55.0;
    for (r, row) in counts.iter().enumerate() {
        let row_total: u64 = row.iter().sum();
        for (c, &count) in row.iter().enumerate() {
            let fraction = if row_total > 0 {
                count as f64 / row_total as f64
            } else {
                0.0
            };
            let (cx, cy) = (x0 + c as i32 * cell, y0 + r as i32 * cell);
            root.draw(&Rectangle::new(
                [(cx, cy), (cx + cell, cy + cell)],
                heat_color(fraction).filled(),
            ))
            .map_err(draw_err)?;
            let ink: RGBColor = if fraction > 0.55 {
                WHITE
            } else if count == 0 {
                RGBColor(150, 150, 150)
            } else {
                BLACK
            };
            let center = (cx + cell / 2, cy + cell / 2);
            let count_style = text_style(count_size).color(&ink);
            if show_percent && count > 0 {
                let percent_style = text_style(count_size * 0.6).color(&ink);
                let text = Text::new(
                    count.to_string(),
                    (center.0, center.1 + (count_size * 0.1) as i32),
                    count_style.pos(Pos::new(HPos::Center, VPos::Bottom)),
                );
                root.draw(&text).map_err(draw_err)?;
                let text = Text::new(
                    format!("{:.0}%", 100.0 * fraction),
                    (center.0, center.1 + (count_size * 0.2) as i32),
                    percent_style.pos(Pos::new(HPos::Center, VPos::Top)),
                );
                root.draw(&text).map_err(draw_err)?;
            } else {
                let text = Text::new(
                    count.to_string(),
                    center,
                    count_style.pos(Pos::new(HPos::Center, VPos::Center)),
                );
                root.draw(&text).map_err(draw_err)?;
            }
        }
    }
    let frame = [(x0, y0), (x0 + grid, y0 + grid)];
    root.draw(&Rectangle::new(frame, BLACK.mix(0.6).stroke_width(1)))
        .map_err(draw_err)?;

    // Class labels: rows on the left, columns below (rotated when they do not fit a cell).
    for (i, l) in labels.iter().enumerate() {
        let mid = i as i32 * cell + cell / 2;
        let row_label = Text::new(
            l.clone(),
            (x0 - pad, y0 + mid),
            label_style.pos(Pos::new(HPos::Right, VPos::Center)),
        );
        root.draw(&row_label).map_err(draw_err)?;
        let col_style = if rotate {
            label_style
                .transform(FontTransform::Rotate270)
                .pos(Pos::new(HPos::Right, VPos::Center))
        } else {
            label_style.pos(Pos::new(HPos::Center, VPos::Top))
        };
        let col_label = Text::new(l.clone(), (x0 + mid, y0 + grid + pad / 2), col_style);
        root.draw(&col_label).map_err(draw_err)?;
    }
    let col_labels_h = if rotate { label_w } else { label_h };
    let x_desc = Text::new(
        "predicted class",
        (x0 + grid / 2, y0 + grid + pad / 2 + col_labels_h + pad),
        axis_style.pos(Pos::new(HPos::Center, VPos::Top)),
    );
    root.draw(&x_desc).map_err(draw_err)?;
    let y_desc = Text::new(
        "true class",
        (x0 - pad - label_w - pad - axis_h / 2, y0 + grid / 2),
        axis_style
            .transform(FontTransform::Rotate270)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    );
    root.draw(&y_desc).map_err(draw_err)?;

    // Colour bar of the row-normalised fraction.
    let bx = x0 + grid + 2 * pad;
    for py in 0..grid {
        let fraction = 1.0 - py as f64 / (grid - 1).max(1) as f64;
        root.draw(&Rectangle::new(
            [(bx, y0 + py), (bx + bar_w, y0 + py + 1)],
            heat_color(fraction).filled(),
        ))
        .map_err(draw_err)?;
    }
    root.draw(&Rectangle::new(
        [(bx, y0), (bx + bar_w, y0 + grid)],
        BLACK.mix(0.6).stroke_width(1),
    ))
    .map_err(draw_err)?;
    for percent in [0, 25, 50, 75, 100] {
        let py = y0 + grid - (grid as f64 * percent as f64 / 100.0).round() as i32;
        root.draw(&PathElement::new(
            vec![(bx + bar_w, py), (bx + bar_w + pad / 3, py)],
            BLACK.mix(0.6).stroke_width(1),
        ))
        .map_err(draw_err)?;
        let tick = Text::new(
            format!("{percent}%"),
            (bx + bar_w + pad / 2, py),
            bar_tick_style.pos(Pos::new(HPos::Left, VPos::Center)),
        );
        root.draw(&tick).map_err(draw_err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_plot_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("loss.png");
        std::fs::write(&path, b"the old plot").unwrap();
        let failed = render_png(&path, (64, 48), |_| anyhow::bail!("drawing failed"));
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"the old plot");
        let plot = LinePlot::new("loss", "epoch", "loss")
            .series(Series::line("train", vec![(0.0, 1.0), (1.0, 0.5)]))
            .size(160, 120);
        plot.save_png(&path).unwrap();
        assert!(std::fs::read(&path).unwrap().starts_with(b"\x89PNG"));
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "only loss.png: {left:?}");
    }

    #[test]
    fn ranges_handle_degenerate_data() {
        assert_eq!(padded_range(None), (0.0, 1.0));
        assert_eq!(padded_range(Some((0.0, 0.0))), (-0.5, 0.5));
        let (lo, hi) = padded_range(Some((5.0, 5.0)));
        assert!(lo < 5.0 && hi > 5.0);
        let (lo, hi) = padded_range(Some((0.0, 10.0)));
        assert!((lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12);
        let (lo, hi) = log_range(Some((3.0, 3.0)));
        assert!(lo < 3.0 && hi > 3.0 && lo > 0.0);
        assert_eq!(log_range(None), (1.0, 10.0));
        assert_eq!(
            finite_bounds([f64::NAN, 2.0, f64::INFINITY, -1.0]),
            Some((-1.0, 2.0))
        );
        assert_eq!(finite_bounds([f64::NAN]), None);
    }

    #[test]
    fn log_ticks_exist_for_narrow_ranges() {
        assert_eq!(log_ticks(0.5, 7.5, 10), vec![0.5, 1.0, 2.0, 5.0]);
        assert_eq!(log_ticks(0.9, 1100.0, 10), vec![1.0, 10.0, 100.0, 1000.0]);
        assert!(log_ticks(1.01, 1.2, 10).len() >= 2);
        assert!(log_ticks(1e-300, 1e300, 8).len() <= 8);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(linear_label(0.30000000000000004, 0.0, 1.0), "0.3");
        assert_eq!(linear_label(0.025, 0.0, 0.25), "0.025");
        assert_eq!(linear_label(1e-17, 0.0, 1.0), "0");
        assert_eq!(linear_label(1500000.0, 0.0, 2e6), "1.5e6");
        assert_eq!(linear_label(250.0, 0.0, 1000.0), "250");
        assert_eq!(significant_label(0.001), "0.001");
        assert_eq!(significant_label(1e-4), "1e-4");
        assert_eq!(significant_label(200.0), "200");
        assert_eq!(significant_label(2.5e6), "2.5e6");
    }

    #[test]
    fn heat_colors_span_the_map() {
        assert_eq!(heat_color(0.0), RGBColor(247, 251, 255));
        assert_eq!(heat_color(1.0), RGBColor(8, 48, 107));
        assert_eq!(heat_color(f64::NAN), heat_color(0.0));
    }

    #[test]
    fn bins_from_samples_counts_everything() {
        let bins = Histogram::bins_from_samples(&[1.0, 2.0, 3.0, 4.0, f64::NAN], 3);
        assert_eq!(bins.len(), 3);
        assert_eq!(bins.iter().map(|b| b.2).sum::<u64>(), 4);
        assert_eq!(bins[2].1, 4.0);
        assert!(Histogram::bins_from_samples(&[], 3).is_empty());
        assert_eq!(Histogram::bins_from_samples(&[2.0, 2.0], 2)[1].2, 2);
    }
}
