//! `robocap`: the lab's command line for RoboCAP: pour, record, classify, evaluate, benchmark,
//! and the virtual rig.
//!
//! One module per subcommand under `src/bin/robocap/`, each with its clap `Args` struct and a
//! `run(args) -> anyhow::Result<()>`; adding a subcommand is one module, one enum variant and
//! one match arm here. The work itself lives in the library (`robocap::predict`,
//! `robocap::eval`), so the evaluators, tests and the controller share it.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[path = "robocap/bench_loop.rs"]
mod bench_loop;
#[path = "robocap/classify.rs"]
mod classify;
#[path = "robocap/collect_owe.rs"]
mod collect_owe;
#[path = "robocap/common.rs"]
mod common;
#[path = "robocap/eval_classify.rs"]
mod eval_classify;
#[path = "robocap/eval_pour.rs"]
mod eval_pour;
#[path = "robocap/eval_pwp.rs"]
mod eval_pwp;
#[path = "robocap/eval_replay.rs"]
mod eval_replay;
#[path = "robocap/exit.rs"]
mod exit;
#[path = "robocap/home.rs"]
mod home;
#[path = "robocap/pour.rs"]
mod pour;
#[path = "robocap/predict.rs"]
mod predict;
#[path = "robocap/record.rs"]
mod record;
#[path = "robocap/rig.rs"]
mod rig;
#[path = "robocap/sim.rs"]
mod sim;
#[path = "robocap/soak.rs"]
mod soak;

const ABOUT: &str =
    "RoboCAP: capacitive-sensing precision pouring and classification with a UFactory xArm 7";

const LONG_ABOUT: &str = "\
RoboCAP: capacitive-sensing precision pouring and material classification with a UFactory
xArm 7 whose gripper jaws carry 5 copper electrodes each, read by two Teensy LC at 100 Hz.

A Poured Weight Predictor (PWP) reads each 0.1 s window of the 10 capacitance signals and
estimates the grams leaving the container; a pinned 100 Hz control thread rotates the wrist
back once the estimate reaches the stop weight that the substance's overpour calibration gives
for the target. A classifier names the container and the substance from one 2 s closing of the
gripper.

Every live command runs on the lab's arm with --config robocap.toml (docs/deployment.md) or,
without it, on the built-in virtual rig (simulated Teensys and scale on pseudo-terminals, a
simulated xArm 7 on loopback TCP) through the same serial and TCP code.

  pour, home, classify          one pour of a requested weight; bring the wrist upright; one grasp
  record, collect-owe           training pours for a PWP; uncorrected pours for an overpour fit
  predict, eval-pwp             run a PWP over recorded pours; its cross-validated tracking
  eval-replay, eval-pour        the stop decision on real recordings; the paper's 200-pour test
  eval-classify                 Table I of the paper on a grasp set
  bench-loop, soak              the loop's latency against a bare thread; pours for hours
  rig, sim                      the virtual rig as a server; simulated pour and grasp datasets

Training is the other binary's: robocap-train pwp | owe | classify | bc (robocap-train --help).
A new substance from nothing to a calibrated pour: docs/new-substance.md.

Logging goes to stderr; set RUST_LOG (e.g. RUST_LOG=debug) to see more. Errors name the file
at fault and make the exit code non-zero (the codes are listed below). `robocap help <command>`
explains each command.

Examples:
  robocap pour --target 100 --substance water
  robocap pour --target 100 --substance water --config robocap.toml
  robocap record --substance honey --trials 8 --out runs/honey-pours
  robocap eval-pwp --dataset ../shared/data/robocap-pours-2023 --model models/pwp-cv";

#[derive(Debug, Parser)]
#[command(name = "robocap", version, about = ABOUT, long_about = LONG_ABOUT, after_long_help = exit::HELP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    #[command(about = predict::ABOUT, long_about = predict::LONG_ABOUT)]
    Predict(predict::PredictArgs),
    #[command(name = "eval-pwp", about = eval_pwp::ABOUT, long_about = eval_pwp::LONG_ABOUT)]
    EvalPwp(eval_pwp::EvalPwpArgs),
    #[command(name = "eval-replay", about = eval_replay::ABOUT, long_about = eval_replay::LONG_ABOUT)]
    EvalReplay(eval_replay::EvalReplayArgs),
    #[command(name = "eval-pour", about = eval_pour::ABOUT, long_about = eval_pour::LONG_ABOUT)]
    EvalPour(eval_pour::EvalPourArgs),
    #[command(name = "eval-classify", about = eval_classify::ABOUT, long_about = eval_classify::LONG_ABOUT)]
    EvalClassify(eval_classify::EvalClassifyArgs),
    #[command(about = rig::ABOUT, long_about = rig::LONG_ABOUT)]
    Rig(Box<rig::RigArgs>),
    #[command(about = sim::ABOUT, long_about = sim::LONG_ABOUT)]
    Sim(sim::SimArgs),
    #[command(name = "collect-owe", about = collect_owe::ABOUT, long_about = collect_owe::LONG_ABOUT, after_long_help = exit::HELP)]
    CollectOwe(collect_owe::CollectOweArgs),
    #[command(about = pour::ABOUT, long_about = pour::LONG_ABOUT, after_long_help = exit::HELP)]
    Pour(pour::PourArgs),
    #[command(about = record::ABOUT, long_about = record::LONG_ABOUT, after_long_help = exit::HELP)]
    Record(record::RecordArgs),
    #[command(about = home::ABOUT, long_about = home::LONG_ABOUT)]
    Home(home::HomeArgs),
    #[command(about = classify::ABOUT, long_about = classify::LONG_ABOUT)]
    Classify(classify::ClassifyArgs),
    #[command(name = "bench-loop", about = bench_loop::ABOUT, long_about = bench_loop::LONG_ABOUT)]
    BenchLoop(bench_loop::BenchLoopArgs),
    #[command(about = soak::ABOUT, long_about = soak::LONG_ABOUT)]
    Soak(soak::SoakArgs),
}

fn main() -> ExitCode {
    common::limit_malloc_arenas();
    common::init_tracing();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Predict(args) => predict::run(args),
        Command::EvalPwp(args) => eval_pwp::run(args),
        Command::EvalReplay(args) => eval_replay::run(args),
        Command::EvalPour(args) => eval_pour::run(args),
        Command::EvalClassify(args) => eval_classify::run(args),
        Command::Rig(args) => rig::run(*args),
        Command::Sim(args) => sim::run(args),
        Command::CollectOwe(args) => collect_owe::run(args),
        Command::Pour(args) => pour::run(args),
        Command::Record(args) => record::run(args),
        Command::Home(args) => home::run(args),
        Command::Classify(args) => classify::run(args),
        Command::BenchLoop(args) => bench_loop::run(args),
        Command::Soak(args) => soak::run(args),
    };
    match result {
        Ok(()) => ExitCode::from(exit::DONE),
        Err(e) => {
            match e.downcast_ref::<exit::Exit>() {
                // An ending with its own code (an aborted pour): its line, not an "error".
                Some(x) => eprintln!("robocap: {x}"),
                None => eprintln!("error: {}", error_chain(&e)),
            }
            exit::exit_code(&e)
        }
    }
}

/// The error and its causes joined by `: `, leaving out a cause whose text the previous
/// message already contains (errors that print their source as well as returning it).
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut previous = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !previous.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        previous = text;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_is_well_formed() {
        Cli::command().debug_assert();
    }

    #[test]
    fn a_command_line_that_does_not_parse_has_the_usage_code() {
        let e = Cli::try_parse_from(["robocap", "pour", "--no-such-flag"]).unwrap_err();
        assert_eq!(e.exit_code(), i32::from(exit::USAGE));
    }

    #[test]
    fn error_chain_drops_repeated_causes() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let e = anyhow::Error::new(io)
            .context("m.json: gone")
            .context("loading m");
        assert_eq!(error_chain(&e), "loading m: m.json: gone");
    }
}
