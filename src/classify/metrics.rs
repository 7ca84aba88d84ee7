//! Accuracies and confusion matrices of a classifier, as pure functions of (true, predicted)
//! combined classes. Container and substance accuracy are read off the combined prediction:
//! a closing counts for containers when the predicted combination's container is right.

use super::classes::ClassList;
use serde::Serialize;

/// `counts[true][predicted]` over `n` classes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Confusion {
    /// Rows: true class; columns: predicted class.
    pub counts: Vec<Vec<u64>>,
}

impl Confusion {
    /// An empty `n x n` matrix.
    pub fn new(n: usize) -> Self {
        Confusion {
            counts: vec![vec![0; n]; n],
        }
    }

    /// Counts one closing.
    pub fn add(&mut self, truth: usize, predicted: usize) {
        self.counts[truth][predicted] += 1;
    }

    /// Closings counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    /// Share on the diagonal (0 when empty).
    pub fn accuracy(&self) -> f64 {
        let total = self.total();
        if total == 0 {
            return 0.0;
        }
        let right: u64 = (0..self.counts.len()).map(|i| self.counts[i][i]).sum();
        right as f64 / total as f64
    }
}

/// What Table I reports for one model on its test closings, with the confusion matrices.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassifierScores {
    /// Closings judged.
    pub closings: u64,
    /// Share whose predicted container is right.
    pub container_accuracy: f64,
    /// Share whose predicted substance is right.
    pub substance_accuracy: f64,
    /// Share whose container and substance are both right.
    pub overall_accuracy: f64,
    /// Containers x containers.
    pub containers: Confusion,
    /// Substances x substances.
    pub substances: Confusion,
    /// Combined classes x combined classes.
    pub combined: Confusion,
}

impl ClassifierScores {
    /// Scores of `(true, predicted)` combined classes.
    pub fn from_pairs(
        classes: &ClassList,
        pairs: impl IntoIterator<Item = (usize, usize)>,
    ) -> Self {
        let mut containers = Confusion::new(classes.containers.len());
        let mut substances = Confusion::new(classes.substances.len());
        let mut combined = Confusion::new(classes.combined_len());
        for (truth, predicted) in pairs {
            let (tc, ts) = classes.split(truth);
            let (pc, ps) = classes.split(predicted);
            containers.add(tc, pc);
            substances.add(ts, ps);
            combined.add(truth, predicted);
        }
        ClassifierScores {
            closings: combined.total(),
            container_accuracy: containers.accuracy(),
            substance_accuracy: substances.accuracy(),
            overall_accuracy: combined.accuracy(),
            containers,
            substances,
            combined,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn container_and_substance_are_read_off_the_combined_prediction() {
        let classes = ClassList {
            containers: vec!["glass".into(), "pp".into()],
            substances: vec!["rice".into(), "water".into()],
        };
        // glass/rice -> glass/water (container right), pp/water -> pp/water (both right),
        // pp/rice -> glass/rice (substance right).
        let s = ClassifierScores::from_pairs(&classes, [(0, 1), (3, 3), (2, 0)]);
        assert_eq!(s.closings, 3);
        assert!((s.container_accuracy - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.substance_accuracy - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.overall_accuracy - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.containers.counts, vec![vec![1, 0], vec![1, 1]]);
        assert_eq!(s.substances.counts[0], vec![1, 1]);
    }
}
