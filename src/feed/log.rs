//! What a feed keeps of one pour: every tick's record and every scale reading. The feeds
//! fill it (the lockstep feed directly, the real-time session from its telemetry ring on the
//! recorder thread); [`crate::live::record`] turns it into a trial and a plot.

use robocap_controller::TickRecord;

/// Everything recorded during one pour.
#[derive(Debug, Clone, Default)]
pub struct PourLog {
    /// One per tick, in order.
    pub ticks: Vec<TickRecord>,
    /// Scale readings: (seconds on the ticks' clock, grams).
    pub scale: Vec<(f64, f64)>,
}

/// Readings in the last this-many seconds are averaged for the final weight.
const SETTLED_SPAN_S: f64 = 0.5;

impl PourLog {
    /// A log with room for `seconds` of ticks (so that the recorder does not reallocate
    /// during an ordinary pour).
    pub fn with_capacity_s(seconds: f64) -> PourLog {
        let ticks = (seconds * 100.0).ceil() as usize;
        PourLog {
            ticks: Vec::with_capacity(ticks),
            scale: Vec::with_capacity(ticks / 5),
        }
    }

    /// The scale's final weight: the median of the readings in the last 0.5 s; `None`
    /// without readings.
    pub fn settled_scale_g(&self) -> Option<f64> {
        let end = self.scale.last()?.0;
        let mut last: Vec<f64> = self
            .scale
            .iter()
            .filter(|(t, _)| *t >= end - SETTLED_SPAN_S)
            .map(|&(_, g)| g)
            .collect();
        last.sort_by(f64::total_cmp);
        Some(last[last.len() / 2])
    }

    /// Whether any tick carried a frame (a trial needs capacitance).
    pub fn has_frames(&self) -> bool {
        self.ticks.iter().any(|r| !r.frames.as_slice().is_empty())
    }
}
