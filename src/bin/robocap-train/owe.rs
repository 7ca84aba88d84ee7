//! `robocap-train owe`: per-substance overpour polynomials from recorded pours.

use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::dataset::{Dataset, Trial};
use robocap::plot::{LinePlot, Series};
use robocap::train::owe::{fit_owe, write_calibration, OweFit};
use std::path::{Path, PathBuf};

pub const LONG_ABOUT: &str = "\
Fit the Overpoured Weight Estimation (OWE) polynomial of each substance to recorded pours.

When the pour controller starts rotating back, more still reaches the receiver: what is in the
air, and what leaves the lip while the container turns upright. For each pour,

  x = the PWP estimate at which rotate-back began   (meta.json estimate_at_stop_g)
  y = final_g - x, the overpour                      (meta.json final_g: the scale at the end)

and ordinary least squares fits y = c0 + c1 x + c2 x^2 per substance. The controller then
rotates back at the stop weight that solves x + y(x) = target. y also absorbs whatever the
estimate leads or lags the truth, so it may be negative (a PWP that runs ahead of the scale).

The overpour also depends on the flow at rotate-back. Where every pour records the controller's
flow at the stop (meta.json flow_at_stop_g_s, r in g/s: the estimate's rise over the last
0.2 s), a second model y = c0 + c1 x + c2 x^2 + c3 r is fitted too, and chosen only when its
leave-one-out RMS is lower than the quadratic's (and there are at least 6 such pours). Its file
is robocap-owe/2 (c3, flow_ref_g_s = the pours' mean flow, flow_range_g_s); the controller then
rotates back once the estimate reaches the stop weight at the flow it sees. Pours recorded
without the flow leave the quadratic only, and the output says so.
Pours whose meta.json outcome is not \"done\", that lack either number, or whose rotate-back
began short of their stop_weight_g (the largest tilt or the time limit ended the pour) are
skipped and listed. The pour recorder (robocap collect-owe, the live controller) writes all
these keys.

It writes OUT-DIR/owe-<substance>.toml (the pour controller's calibration, with a [fit] table of
statistics: both models' leave-one-out RMS and which was chosen) and OUT-DIR/owe-<substance>.png
(overpour against x, with the fitted curve at the mean flow). It prints n, the model chosen, the
coefficients, the RMS residual and the leave-one-out RMS residual of each model: the latter
(each pour predicted by the fit to the others) is the honest error a new pour will see.

Refit whenever what happens after rotate-back changes: another rig, container, fill, scale or
receiver height, another rotate-back speed (control.back_deg_s), or a new PWP model (its
estimate is x). Collect the pours with the controller uncorrected: on the virtual rig with
`robocap collect-owe`, on a real rig with pours that rotate back at a range of stop values.

Examples:
  robocap collect-owe --substance water,rice --stops 30:110:10 --repeats 3 --out /tmp/owe-sim
  robocap-train owe --dataset /tmp/owe-sim --out-dir calibration/sim
  robocap-train owe --dataset lab-pours --substance water --out-dir calibration";

#[derive(Args)]
pub struct OweArgs {
    /// Dataset folder (robocap-dataset/1, kind pour, meta.json with final_g and
    /// estimate_at_stop_g).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Fit these substances only (comma-separated or repeated); default: every substance in
    /// the dataset.
    #[arg(long, value_delimiter = ',', value_name = "S")]
    pub substance: Vec<String>,
    /// Folder for owe-<substance>.toml and .png (existing files are replaced).
    #[arg(long, value_name = "DIR")]
    pub out_dir: PathBuf,
    /// Do not draw the plots.
    #[arg(long)]
    pub no_plots: bool,
}

pub fn run(args: OweArgs) -> Result<()> {
    let dataset = Dataset::load(&args.dataset)
        .with_context(|| format!("loading dataset {}", args.dataset.display()))?;
    // The dataset's name, not its machine path: it goes into every calibration written.
    let label = robocap::dataset::dataset_name(&args.dataset);
    let substances = if args.substance.is_empty() {
        dataset.substances()
    } else {
        args.substance.clone()
    };
    if substances.is_empty() {
        bail!("{label}: no trials");
    }
    let trials: Vec<&Trial> = dataset.trials.iter().collect();
    // Fit everything before writing anything: one bad substance writes no file.
    let mut fits = substances
        .iter()
        .map(|s| fit_owe(&trials, s, &label).map_err(anyhow::Error::new))
        .collect::<Result<Vec<_>>>()?;
    // Say which rig the pours came from when the dataset says how it was made.
    let info = &dataset.info.extra;
    let made_by = info
        .get("generator")
        .and_then(|g| g.get("command"))
        .or_else(|| info.get("source"))
        .and_then(|v| v.as_str())
        .map(str::to_owned);
    if let Some(m) = &made_by {
        for f in &mut fits {
            f.calibration.source.push_str(&format!(", made by {m}"));
        }
    }

    println!(
        "{:<10} {:>4} {:>5} {:>9} {:>10} {:>10} {:>11} {:>9} {:>8} {:>8} {:>8} {:>9} {:>8}  x range (g)",
        "substance",
        "n",
        "skip",
        "model",
        "c0",
        "c1",
        "c2",
        "c3",
        "rmse_g",
        "loo_rmse",
        "max|r|",
        "loo_quad",
        "loo_flow"
    );
    for f in &fits {
        let (c, s) = (&f.calibration, &f.stats);
        println!(
            "{:<10} {:>4} {:>5} {:>9} {:>10.4} {:>10.6} {:>11.8} {:>9.5} {:>8.2} {:>8.2} {:>8.2} {:>9.2} {:>8}  {:.1}..{:.1}",
            c.substance,
            s.n,
            f.skipped.len(),
            s.model.name(),
            c.c0,
            c.c1,
            c.c2,
            c.c3,
            s.rmse_g,
            s.loo_rmse_g,
            s.max_abs_residual_g,
            s.quadratic_loo_rmse_g,
            s.flow_loo_rmse_g
                .map_or_else(|| "-".to_owned(), |v| format!("{v:.2}")),
            s.x_min_g,
            s.x_max_g
        );
    }
    for f in &fits {
        let (c, s) = (&f.calibration, &f.stats);
        match &f.comparison.flow {
            Err(why) => println!("{}: no flow model: {why}", c.substance),
            Ok(flow) => println!(
                "{}: flow model fitted on flows {:.1}..{:.1} g/s (mean {:.1}); chosen: {} \
                 (leave-one-out rmse {:.2} g quadratic, {:.2} g flow)",
                c.substance,
                flow.flow_range_g_s[0],
                flow.flow_range_g_s[1],
                flow.flow_ref_g_s,
                s.model.name(),
                s.quadratic_loo_rmse_g,
                flow.fit.loo_rmse_g(),
            ),
        }
    }
    for f in &fits {
        for k in &f.skipped {
            println!(
                "skipped {} ({}): {}",
                k.id, f.calibration.substance, k.reason
            );
        }
    }
    for f in &fits {
        let model = match f.stats.model {
            robocap::train::owe::OweModel::Quadratic => {
                "overpour_g = final_g - x = c0 + c1 x + c2 x^2, x = the PWP estimate at rotate-back."
            }
            robocap::train::owe::OweModel::Flow => {
                "overpour_g = final_g - x = c0 + c1 x + c2 x^2 + c3 r, x = the PWP estimate at \
                 rotate-back, r = the controller's flow then (g/s)."
            }
        };
        let comment = format!(
            "Overpour polynomial of {} fitted by `robocap-train owe` on {label}{}.\n\
             {model}\n\
             n = {}, rmse {:.2} g, leave-one-out rmse {:.2} g ({} model; quadratic {:.2} g, \
             flow {}); plot: owe-{}.png.",
            f.calibration.substance,
            made_by
                .as_ref()
                .map_or(String::new(), |m| format!(" (pours made by `{m}`)")),
            f.stats.n,
            f.stats.rmse_g,
            f.stats.loo_rmse_g,
            f.stats.model.name(),
            f.stats.quadratic_loo_rmse_g,
            f.stats
                .flow_loo_rmse_g
                .map_or_else(|| "not fitted".to_owned(), |v| format!("{v:.2} g")),
            f.calibration.substance
        );
        let path = write_calibration(f, &args.out_dir, &comment)?;
        println!("wrote {}", path.display());
        if !args.no_plots {
            let png = args
                .out_dir
                .join(format!("owe-{}.png", f.calibration.substance));
            plot(f, &png, &label).with_context(|| format!("drawing {}", png.display()))?;
            println!("wrote {}", png.display());
        }
    }
    Ok(())
}

/// Overpour against the estimate at rotate-back, with the fitted curve.
fn plot(fit: &OweFit, path: &Path, dataset: &str) -> Result<()> {
    let (cal, s) = (&fit.calibration, &fit.stats);
    let points: Vec<(f64, f64)> = fit.points.iter().map(|p| (p.x_g, p.overpour_g)).collect();
    let (lo, hi) = (s.x_min_g, s.x_max_g);
    let curve: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let x = lo + (hi - lo) * f64::from(i) / 100.0;
            (x, cal.overpour_g(x))
        })
        .collect();
    let name = Path::new(dataset)
        .file_name()
        .map_or(dataset.to_owned(), |n| n.to_string_lossy().into_owned());
    LinePlot::new(
        format!(
            "overpour of {} ({name}): n {}, rmse {:.2} g, LOO rmse {:.2} g",
            cal.substance, s.n, s.rmse_g, s.loo_rmse_g
        ),
        "estimate at rotate-back x (g)",
        "final - x (g)",
    )
    .series(Series::points("pours", points))
    .series(Series::line(
        if cal.has_flow() {
            format!(
                "{:.3} + {:.4} x + {:.6} x^2 + {:.4} r at r = {:.1} g/s",
                cal.c0,
                cal.c1,
                cal.c2,
                cal.c3,
                cal.plan_flow_g_s()
            )
        } else {
            format!("{:.3} + {:.4} x + {:.6} x^2", cal.c0, cal.c1, cal.c2)
        },
        curve,
    ))
    .hline(0.0, "0")
    .save_png(path)
}
