//! The flow the controller sees: how fast its own estimate of poured grams rises.
//!
//! The tick owns the estimate, so the tick measures its rate: after every frame in Forward the
//! estimate goes into a fixed ring of the last [`FLOW_WINDOW_FRAMES`] + 1 values, and the flow
//! is the rise from the oldest to the newest divided by the time between them. A stop rule
//! reads it in [`crate::StopQuery::flow_g_s`]; the transition out of Forward records it
//! ([`crate::Reason::StopWeight`], [`crate::Outcome::flow_at_stop_g_s`]).

use crate::SAMPLE_PERIOD_NS;

/// Frames the flow is measured over: 0.2 s at 100 Hz, two PWP windows. One window's grams
/// (`dw_g` of a single 0.1 s window, one forward of the network) are noisy, and a rule that
/// scaled its stop weight by them would act on that noise; the estimate's rise over two
/// windows averages twenty overlapping forwards and still follows a flow that changes within
/// a second.
pub const FLOW_WINDOW_FRAMES: usize = 20;

/// Values the ring keeps: the rise over [`FLOW_WINDOW_FRAMES`] frames needs one more.
const RING: usize = FLOW_WINDOW_FRAMES + 1;

/// The estimate after each of the last frames in Forward, and its rise per second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateFlow {
    ring: [f64; RING],
    /// Where the next value goes.
    head: usize,
    /// Values held, `0..=RING`.
    len: usize,
}

impl Default for EstimateFlow {
    fn default() -> Self {
        EstimateFlow::new()
    }
}

impl EstimateFlow {
    /// An empty ring.
    pub const fn new() -> EstimateFlow {
        EstimateFlow {
            ring: [0.0; RING],
            head: 0,
            len: 0,
        }
    }

    /// Forgets every value (a new forward pour).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// The estimate after one more frame, g.
    pub fn push(&mut self, estimate_g: f64) {
        self.ring[self.head] = estimate_g;
        self.head = (self.head + 1) % RING;
        self.len = (self.len + 1).min(RING);
    }

    /// The estimate's rise over the last [`FLOW_WINDOW_FRAMES`] frames divided by their
    /// time, g/s; over the frames there are early in the pour, 0 before two.
    pub fn g_s(&self) -> f64 {
        if self.len < 2 {
            return 0.0;
        }
        let newest = self.ring[(self.head + RING - 1) % RING];
        let oldest = self.ring[(self.head + RING - self.len) % RING];
        let seconds = (self.len - 1) as f64 * SAMPLE_PERIOD_NS as f64 * 1e-9;
        (newest - oldest) / seconds
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flow_is_the_rise_over_the_last_two_tenths_of_a_second() {
        let mut f = EstimateFlow::new();
        assert_eq!(f.g_s(), 0.0);
        f.push(1.0);
        assert_eq!(f.g_s(), 0.0, "one value: no rise yet");
        f.push(1.5);
        assert!((f.g_s() - 50.0).abs() < 1e-9, "{}", f.g_s());
        // 0.5 g per frame for 100 frames: 50 g/s over the ring's 20 frames.
        for k in 2..100 {
            f.push(1.0 + 0.5 * k as f64);
        }
        assert!((f.g_s() - 50.0).abs() < 1e-9, "{}", f.g_s());
        // A step 25 frames ago is out of the window; one 10 frames ago is in it.
        let mut g = EstimateFlow::new();
        for k in 0..40 {
            g.push(if k < 15 { 0.0 } else { 10.0 });
        }
        assert_eq!(g.g_s(), 0.0);
        g.clear();
        for k in 0..40 {
            g.push(if k < 30 { 0.0 } else { 10.0 });
        }
        assert!((g.g_s() - 10.0 / 0.2).abs() < 1e-9, "{}", g.g_s());
        g.clear();
        assert_eq!(g.g_s(), 0.0);
    }
}
