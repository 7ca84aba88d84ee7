//! What every subcommand shares: logging, loading with context, progress bars.

use anyhow::{Context, Result};
use robocap::dataset::Dataset;
use robocap::pwp::PwpModel;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Logs to stderr, filtered by `RUST_LOG` (default `info`).
/// Two malloc arenas instead of glibc's eight per core. Every pour starts a dozen short-lived
/// threads (readers, arm link, recorder, and the virtual rig's), each of which would get an
/// arena of its own whose freed memory stays resident, the more so under `mlockall`: back to
/// back pours then grew the process by about 2 MB each for their first 20. Nothing allocates
/// on the real-time path, so arena contention costs nothing there.
pub fn limit_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; called first thing in main, before
    // any thread exists.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 2);
    }
}

pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .init();
}

/// Loads a PWP and its card, the error naming the file.
pub fn load_model(path: &Path) -> Result<PwpModel> {
    let model =
        PwpModel::load(path).with_context(|| format!("loading model {}", path.display()))?;
    tracing::info!(
        model = %path.display(),
        substances = %model.card.substances.join(","),
        "loaded PWP"
    );
    Ok(model)
}

/// Loads a dataset, the error naming the folder (and the trial files at fault).
pub fn load_dataset(path: &Path) -> Result<Dataset> {
    let dataset =
        Dataset::load(path).with_context(|| format!("loading dataset {}", path.display()))?;
    tracing::info!(dataset = %path.display(), trials = dataset.trials.len(), "loaded dataset");
    Ok(dataset)
}

/// A progress bar on stderr when it is a terminal, hidden otherwise.
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    let style = indicatif::ProgressStyle::with_template(&format!(
        "{{spinner}} {what} [{{bar:30}}] {{pos}}/{{len}} {{msg}} ({{elapsed}}, eta {{eta}})"
    ))
    .expect("valid template")
    .progress_chars("=> ");
    bar.set_style(style);
    bar
}

/// Creates a folder and its parents, the error naming it.
pub fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).with_context(|| format!("creating {}", path.display()))
}

/// Every model named on the command line ([`expand_model_paths`]), loaded, with the path of
/// each as its label in tables.
pub fn load_models(paths: &[PathBuf]) -> Result<(Vec<PwpModel>, Vec<String>)> {
    let paths = expand_model_paths(paths)?;
    let models = paths
        .iter()
        .map(|p| load_model(p))
        .collect::<Result<Vec<_>>>()?;
    let labels = paths.iter().map(|p| p.display().to_string()).collect();
    Ok((models, labels))
}

/// The weight files named on the command line, a folder standing for every `*.safetensors`
/// inside it (sorted), as `robocap-train pwp --cv` writes its fold models.
pub fn expand_model_paths(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut inside: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("reading {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "safetensors"))
                .collect();
            inside.sort();
            if inside.is_empty() {
                anyhow::bail!("{}: no .safetensors files in this folder", p.display());
            }
            out.extend(inside);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// Stop values, g.
#[derive(Debug, Clone)]
pub struct Stops(pub Vec<f64>);

pub fn parse_stops(s: &str) -> Result<Stops, String> {
    let num = |v: &str| -> Result<f64, String> {
        let g: f64 = v
            .trim()
            .parse()
            .map_err(|_| format!("`{v}` is not a number of grams"))?;
        if g.is_finite() && g > 0.0 {
            Ok(g)
        } else {
            Err(format!("{g} is not a positive number of grams"))
        }
    };
    let parts: Vec<&str> = s.split(':').collect();
    let stops = match parts.as_slice() {
        [one] => one.split(',').map(num).collect::<Result<Vec<_>, _>>()?,
        [a, b, step] => {
            let (a, b, step) = (num(a)?, num(b)?, num(step)?);
            if b < a {
                return Err(format!("the range {s} ends below its start"));
            }
            let n = ((b - a) / step + 1e-9).floor() as usize;
            if n > 10_000 {
                return Err(format!("{s} makes {n} stop values"));
            }
            (0..=n).map(|i| a + i as f64 * step).collect()
        }
        _ => {
            return Err(format!(
                "`{s}`: expected start:end:step or a comma-separated list"
            ))
        }
    };
    Ok(Stops(stops))
}

/// The shipped models' folder: here, or where robocap was built from.
pub fn project_dir() -> Result<PathBuf> {
    let here = std::env::current_dir()?;
    Ok(if here.join("models/pwp.safetensors").exists() {
        here
    } else {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
    })
}

/// Largest target accepted by `pour`, `eval-pour` and `eval-replay`, grams.
pub const MAX_TARGET_G: f64 = 10_000.0;

/// Why `flag`'s `target_g` is not a target, if it is not one: a number of grams in
/// `(0, MAX_TARGET_G]`. One check for every command that takes targets.
pub fn target_problem(flag: &str, target_g: f64) -> Option<String> {
    (!(target_g.is_finite() && target_g > 0.0 && target_g <= MAX_TARGET_G))
        .then(|| format!("{flag} must be a number of grams in (0, {MAX_TARGET_G}], got {target_g}"))
}

/// Every target of a `--targets` list checked ([`target_problem`]), and at least one.
pub fn check_targets(flag: &str, targets_g: &[f64]) -> Result<()> {
    anyhow::ensure!(!targets_g.is_empty(), "{flag} needs at least one target");
    match targets_g.iter().find_map(|&t| target_problem(flag, t)) {
        Some(problem) => anyhow::bail!(problem),
        None => Ok(()),
    }
}

/// Before a live pour of a collection: says what to set up and waits for Enter, unless
/// `no_prompt` (an automated refill station).
pub fn prompt_next(
    stdin: &mut impl std::io::BufRead,
    no_prompt: bool,
    id: &str,
    fill_g: f64,
    substance: &str,
) -> std::io::Result<()> {
    if no_prompt {
        return Ok(());
    }
    println!(
        "next: {id}. Fill the container with {fill_g} g of {substance}, grip it, empty the \
         receiving cup, then press Enter (Ctrl-C to stop)."
    );
    let mut line = String::new();
    stdin.read_line(&mut line).map(|_| ())
}
