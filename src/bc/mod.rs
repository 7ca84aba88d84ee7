//! The behaviour-cloning (BC) baseline for pouring, as in the RoboCAP paper: a network of the
//! PWP's shape that reads the current 0.1 s window, the substance and the target level and
//! says when to rotate back, trained with binary cross entropy on oracle demonstrations.
//!
//! - [`demos`]: simulated pours that rotate back at the moment an oracle chose so that they end
//!   within 2 g of 50/75/100/125 g, with their per-tick labels;
//! - [`model`]: the network ([`paper_architecture`]), its card and checked loading;
//! - [`policy`]: allocation-free inference, [`BcPolicy::rotate_back_probability`];
//! - the stop rule [`crate::stop::BcRule`] ([`crate::stop::bc_controller`]): a pour that
//!   rotates back when the policy's probability exceeds 0.5; `robocap pour --policy bc` does
//!   the same live.
//!
//! The trainer is [`crate::train::bc`] (`robocap-train bc`).
//!
//! # Reproduce the shipped model
//!
//! ```sh
//! robocap-train bc-demos --out out/bc-demos      # 100 demonstrations + late twins, ~10 s
//! robocap-train bc --dataset out/bc-demos --out models/bc.safetensors   # 20 epochs, a few min
//! ```
//! Same seeds, same data: the same weight file (data-parallel gradients summed in a fixed
//! order, as the PWP's trainer).
//!
//! # Choices
//!
//! - **Labels.** The oracle's rotate-back moment is a whole tick `k`; the window ending at
//!   sample `j` is labeled 1 ("rotate back") iff `j >= k`. Sample `k` is read before the wrist
//!   reverses, so the first window labeled 1 is the state the expert decided on.
//! - **Which "rotate back" samples.** A policy deciding in the forward phase only ever sees a
//!   wrist tilting forward. After the moment the demonstration shows the wrist turning back,
//!   which is easy to tell from tilting and says nothing about *when*: trained on the first 20
//!   ticks of the turn, the policy's only forward-looking positive was the one window at the
//!   moment, and with balanced class weights (25:1) it stopped 0.57 s early on held-out
//!   demonstrations and 27.3 g off in closed loop (water and rice, 50 and 100 g, 20 pours).
//!   So every demonstration gets a *late twin* (the same pour tilting on, identical up to the
//!   moment) and the 150 ticks from the moment on are taken from it; the demonstration's own
//!   turning back is not used (`back_ticks = 0`). Same 20 pours: 15.4 g.
//! - **Class imbalance** is handled by sampling, not by weight: the 150 ticks before the
//!   moment are all kept, earlier ones (a cup barely tilted, nothing flowing) every 10th, which
//!   leaves about 235 "keep tilting" against 150 "rotate back" per demonstration while both
//!   sides of the moment keep their per-tick density; a class weight away from 1 moves the
//!   0.5 crossing off the moment (`pos_weight`, see above).
//! - **Best epoch** by the validation BCE on held-out whole demonstrations (20 % of every
//!   substance x target). The log also replays each held-out demonstration tick by tick and
//!   reports when the policy would first have said "back" (`val_timing`).
//!
//! # Measured (lockstep, the shipped model, fill 150 g, seeds unlike the demonstrations')
//!
//! `cargo test --release --test bc -- --ignored --nocapture` (`BC_ALL=1` for all 100):
//! mean |scale settled - target| 15.4 g over water and rice at 50 and 100 g (20 pours), 17.0 g
//! over the five substances at 50/75/100/125 g (100 pours; water 12.9, vinegar 20.2, oil 17.4,
//! rice 17.6, lentils 17.1), mean signed -11.5 g: the policy mostly stops early (it rotates
//! back at the first tick its probability passes 0.5, and a noisy probability passes it first
//! before the moment). The paper: 23.9 g for BC, 3.2 g for PWP + OWE.

pub mod demos;
pub mod model;
pub mod policy;

pub use model::{paper_architecture, BcCard, BcKind, BcModel, BC_MODEL};
pub use policy::{sigmoid, BcPolicy};
