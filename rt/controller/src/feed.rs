//! One way to drive the controller: a [`Feed`] hands each tick its inputs and applies its
//! outputs, and [`run`] (or [`step`], one tick at a time) is the only loop around
//! [`Controller::tick`].
//!
//! Every driver is a feed: the real-time thread (rings drained on absolute deadlines), the
//! simulator in lockstep (virtual time), the replay of a recording (one recorded frame per
//! tick), the tests (scripted inputs). They differ in where time and samples come from and
//! where commands go; the decisions are the same function's.

use crate::tick::{Controller, Outcome, TickInputs, TickOutputs};
use core::ops::ControlFlow;

/// The source of a controller's inputs and the sink of its outputs.
pub trait Feed {
    /// The next tick's inputs (waiting for its deadline, or advancing virtual time to it), or
    /// `None` when the feed is over (a recording ended, a time limit passed).
    fn next(&mut self, controller: &Controller) -> Option<TickInputs<'_>>;

    /// Applies one tick's outputs: the command to the arm, the record to the recorder.
    /// [`ControlFlow::Break`] ends the run before the pour is finished (a replay that has
    /// what it came for).
    fn apply(&mut self, controller: &Controller, outputs: &TickOutputs) -> ControlFlow<()>;
}

/// One tick: the feed's inputs through the controller, its outputs back to the feed. `None`
/// when the feed had no more inputs; otherwise the outputs and whether the feed goes on.
pub fn step<F: Feed + ?Sized>(
    controller: &mut Controller,
    feed: &mut F,
) -> Option<(TickOutputs, ControlFlow<()>)> {
    let inputs = feed.next(controller)?;
    let outputs = controller.tick(&inputs);
    let flow = feed.apply(controller, &outputs);
    Some((outputs, flow))
}

/// Ticks until the pour is finished, the feed runs out or it breaks; the outcome so far.
pub fn run<F: Feed + ?Sized>(controller: &mut Controller, feed: &mut F) -> Outcome {
    while !controller.is_finished() {
        match step(controller, feed) {
            Some((_, ControlFlow::Continue(()))) => {}
            _ => break,
        }
    }
    controller.outcome()
}
