//! The stop plan of one pour: what was asked, and where the rule means to rotate back.

/// The stop decision for one pour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopPlan {
    /// Requested grams.
    pub target_g: f64,
    /// Rotate back once the estimate reaches this, grams.
    pub stop_weight_g: f64,
    /// What the overpour calibration expects to follow, grams.
    pub expected_overpour_g: f64,
    /// Whether the stop weight lies outside the estimates the calibration was fitted on (but
    /// near enough to be used; farther is refused).
    pub extrapolated: bool,
}

impl StopPlan {
    /// A plan that rotates back at the target itself, expecting no overpour (rules that
    /// decide without a stop weight, such as the behaviour-cloning policy).
    pub fn at_target(target_g: f64) -> StopPlan {
        StopPlan {
            target_g,
            stop_weight_g: target_g,
            expected_overpour_g: 0.0,
            extrapolated: false,
        }
    }
}
