//! `robocap eval-classify`: the paper's Table I for container and substance classifiers.

use crate::common::{create_dir, expand_model_paths, load_dataset};
use anyhow::{Context, Result};
use clap::Args;
use robocap::classify::{load_closings, ClassifierModel};
use robocap::eval::classify::{evaluate_classifier, table_one, write_confusion_figures, EvalSet};
use std::path::PathBuf;

pub const ABOUT: &str =
    "Table I: container, substance and overall accuracy of classifiers on their test closings";

pub const LONG_ABOUT: &str = "\
Evaluate container and substance classifiers (robocap-train classify) on a grasp dataset and
print the paper's Table I: for each model, its network (RoboCAP or SLURP), the split it was
trained for, and three accuracies on its test closings:

  container   share of closings whose predicted container is right
  substance   share whose predicted substance is right
  overall     share with both right

The prediction is the most probable container x substance combination (RoboCAP: the largest of
its 81 logits; SLURP: each head's most probable class), so container and substance accuracy are
read off one combined prediction. Each model is judged only on the test closings its card lists
(training.train_trials and validation_trials are never judged), through the same allocation-free
predictor that runs live.

Writes <OUT>/table1.txt, <OUT>/eval.json (every accuracy and confusion matrix) and, per model,
<OUT>/<stem>-containers.png and <stem>-substances.png (rows: true class, columns: predicted;
colour: share of the row), and <stem>-combined.png (all combinations) with --combined.

Examples:
  robocap eval-classify --dataset out/sim-grasps --model models/classify
  robocap eval-classify --dataset out/sim-grasps --model models/classify/robocap-day.safetensors --combined
  robocap eval-classify --dataset out/sim-grasps-seed1 --model models/classifier.safetensors --all-trials";

#[derive(Debug, Args)]
pub struct EvalClassifyArgs {
    /// Grasp dataset (robocap-dataset/1, kind grasp) holding the models' test closings.
    #[arg(long, value_name = "D")]
    pub dataset: PathBuf,
    /// Classifier weights (safetensors, card beside); repeat, or name a folder to take every
    /// `*.safetensors` in it.
    #[arg(long = "model", value_name = "M", required = true)]
    pub models: Vec<PathBuf>,
    /// Output folder for table1.txt, eval.json and the confusion matrices.
    #[arg(long, value_name = "DIR", default_value = "runs/eval-classify")]
    pub out: PathBuf,
    /// Also write the full container x substance confusion matrix of each model.
    #[arg(long)]
    pub combined: bool,
    /// Judge every closing of the dataset instead of the cards' test closings: for data the
    /// models never saw (another simulated seed, a new recording session).
    #[arg(long)]
    pub all_trials: bool,
    /// Skip the PNGs.
    #[arg(long)]
    pub no_plots: bool,
}

pub fn run(args: EvalClassifyArgs) -> Result<()> {
    let dataset = load_dataset(&args.dataset)?;
    let closings = load_closings(&dataset)
        .with_context(|| format!("reading closings of {}", args.dataset.display()))?;
    let set = if args.all_trials {
        EvalSet::AllClosings
    } else {
        EvalSet::TestSplit
    };
    create_dir(&args.out)?;
    let mut evals = Vec::new();
    for path in expand_model_paths(&args.models)? {
        let label = path.display().to_string();
        let model =
            ClassifierModel::load(&path).with_context(|| format!("loading classifier {label}"))?;
        let e = evaluate_classifier(model, &label, &closings, set)?;
        if !args.no_plots {
            let stem = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "model".into());
            for p in write_confusion_figures(&e, &args.out, &stem, args.combined)? {
                println!("wrote {}", p.display());
            }
        }
        evals.push(e);
    }
    let table = table_one(&evals);
    print!("{table}");
    let write = |name: &str, text: String| {
        let p = args.out.join(name);
        robocap::output::write_atomic(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    write("table1.txt", table)?;
    let json = serde_json::to_string_pretty(&evals).expect("evaluation serializes");
    write("eval.json", json + "\n")?;
    println!("wrote {}", args.out.join("table1.txt").display());
    Ok(())
}
