//! Plain-text tables for the terminal: a header, a rule, and right-aligned numeric columns.

use super::crossval::GroupSummary;
use std::fmt::Write as _;

/// A table of strings; the first column is left-aligned, the others right-aligned.
#[derive(Debug, Clone, Default)]
pub struct TextTable {
    headers: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl TextTable {
    /// A table with these column headers.
    pub fn new<S: Into<String>>(headers: impl IntoIterator<Item = S>) -> Self {
        TextTable {
            headers: headers.into_iter().map(Into::into).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row; missing cells are blank, extra cells are dropped.
    pub fn row<S: Into<String>>(&mut self, cells: impl IntoIterator<Item = S>) -> &mut Self {
        let mut cells: Vec<String> = cells.into_iter().map(Into::into).collect();
        cells.resize(self.headers.len(), String::new());
        self.rows.push(cells);
        self
    }

    /// Renders the table, one line per row, each ending in a newline.
    pub fn render(&self) -> String {
        let widths: Vec<usize> = (0..self.headers.len())
            .map(|c| {
                std::iter::once(&self.headers[c])
                    .chain(self.rows.iter().map(|r| &r[c]))
                    .map(|s| s.chars().count())
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        let mut out = String::new();
        let line = |out: &mut String, cells: &[String]| {
            let mut text = String::new();
            for (c, (cell, w)) in cells.iter().zip(&widths).enumerate() {
                if c == 0 {
                    let _ = write!(text, "{cell:<w$}");
                } else {
                    let _ = write!(text, "  {cell:>w$}");
                }
            }
            out.push_str(text.trim_end());
            out.push('\n');
        };
        line(&mut out, &self.headers);
        let total = widths.iter().sum::<usize>() + 2 * widths.len().saturating_sub(1);
        out.push_str(&"-".repeat(total));
        out.push('\n');
        for r in &self.rows {
            line(&mut out, r);
        }
        out
    }
}

/// A number of grams with two decimals, or `n/a`.
pub fn grams(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |g| format!("{g:.2}"))
}

/// The summary table of `robocap eval-pwp`: one row per substance and `overall`; columns
/// trials, tracking error, final |error|, raw level |error| at each level and their mean, and
/// the calibrated mean (all grams, means over trials; `n/a` where no trial has a value, and
/// the calibrated mean followed by `(k/n)` when only k of the n trials had a calibration map).
pub fn pwp_summary_table(groups: &[GroupSummary]) -> String {
    let mut headers = vec![
        "substance".to_string(),
        "trials".into(),
        "tracking".into(),
        "final |err|".into(),
    ];
    if let Some(g) = groups.first() {
        headers.extend(
            g.aggregate
                .levels
                .iter()
                .map(|l| format!("@{}g", l.level_g)),
        );
    }
    headers.extend(["level mean".into(), "calibrated".into()]);
    let mut table = TextTable::new(headers);
    for g in groups {
        let a = &g.aggregate;
        let mut cells = vec![
            g.group.clone(),
            a.trials.to_string(),
            grams(a.tracking_g),
            grams(a.final_abs_error_g),
        ];
        cells.extend(a.levels.iter().map(|l| grams(l.mean_abs_g)));
        cells.push(grams(a.level_mean_abs_g));
        let mut calibrated = grams(a.calibrated_level_mean_abs_g);
        if a.calibrated_trials > 0 && a.calibrated_trials < a.trials {
            calibrated = format!("{calibrated} ({}/{})", a.calibrated_trials, a.trials);
        }
        cells.push(calibrated);
        table.row(cells);
    }
    table.render()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_aligned_columns() {
        let mut t = TextTable::new(["name", "value"]);
        t.row(["water", "1.50"]).row(["overall", "12.25"]);
        let text = t.render();
        assert_eq!(
            text,
            "name     value\n--------------\nwater     1.50\noverall  12.25\n"
        );
    }

    #[test]
    fn summary_table_has_a_row_per_group_and_the_level_columns() {
        use crate::eval::pwp::aggregate;
        let mut partial = aggregate(&[]);
        partial.trials = 4;
        partial.calibrated_trials = 3;
        partial.calibrated_level_mean_abs_g = Some(1.5);
        let groups = [
            GroupSummary {
                group: "water".into(),
                aggregate: partial,
            },
            GroupSummary {
                group: "overall".into(),
                aggregate: aggregate(&[]),
            },
        ];
        let text = pwp_summary_table(&groups);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        for h in [
            "substance",
            "trials",
            "tracking",
            "final |err|",
            "@50g",
            "@125g",
            "calibrated",
        ] {
            assert!(lines[0].contains(h), "{h}: {text}");
        }
        assert!(
            lines[2].starts_with("water") && lines[2].ends_with("1.50 (3/4)"),
            "{text}"
        );
        assert!(
            lines[3].starts_with("overall") && lines[3].ends_with("n/a"),
            "{text}"
        );
    }

    #[test]
    fn grams_format() {
        assert_eq!(grams(Some(1.234)), "1.23");
        assert_eq!(grams(None), "n/a");
    }
}
