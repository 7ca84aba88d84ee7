//! The class lists of a classifier: container and substance names in order, and the combined
//! class `container x substances + substance` that the RoboCAP network's 81 logits stand for.

use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// Container and substance names, each in the order of its class indices.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClassList {
    /// Container names; index = container class.
    pub containers: Vec<String>,
    /// Substance names; index = substance class.
    pub substances: Vec<String>,
}

impl ClassList {
    /// The classes named by `labels` (container, substance) pairs, each list sorted by name, so
    /// that the same set of trials always gives the same indices.
    pub fn from_labels<'a>(labels: impl IntoIterator<Item = (&'a str, &'a str)>) -> Self {
        let (mut containers, mut substances) = (BTreeSet::new(), BTreeSet::new());
        for (c, s) in labels {
            containers.insert(c);
            substances.insert(s);
        }
        ClassList {
            containers: containers.into_iter().map(str::to_owned).collect(),
            substances: substances.into_iter().map(str::to_owned).collect(),
        }
    }

    /// Number of combined classes (containers x substances).
    pub fn combined_len(&self) -> usize {
        self.containers.len() * self.substances.len()
    }

    /// Combined class of a container and a substance class.
    #[inline]
    pub fn combined(&self, container: usize, substance: usize) -> usize {
        container * self.substances.len() + substance
    }

    /// (container, substance) of a combined class.
    #[inline]
    pub fn split(&self, combined: usize) -> (usize, usize) {
        let n = self.substances.len();
        (combined / n, combined % n)
    }

    /// Index of a container name.
    pub fn container_index(&self, name: &str) -> Option<usize> {
        self.containers.iter().position(|c| c == name)
    }

    /// Index of a substance name.
    pub fn substance_index(&self, name: &str) -> Option<usize> {
        self.substances.iter().position(|s| s == name)
    }

    /// `container/substance` name of a combined class (figure labels, tables).
    pub fn combined_name(&self, combined: usize) -> String {
        let (c, s) = self.split(combined);
        format!("{}/{}", self.containers[c], self.substances[s])
    }

    /// Checks that both lists are non-empty and hold no name twice; the error names the list.
    pub fn validate(&self) -> Result<(), ClassListError> {
        for (list, names) in [
            ("containers", &self.containers),
            ("substances", &self.substances),
        ] {
            if names.is_empty() {
                return Err(ClassListError::Empty { list });
            }
            let unique: BTreeSet<&String> = names.iter().collect();
            if unique.len() != names.len() {
                return Err(ClassListError::Repeated { list });
            }
            if let Some(index) = names.iter().position(|n| n.trim().is_empty()) {
                return Err(ClassListError::Blank { list, index });
            }
        }
        Ok(())
    }
}

/// What is wrong with a [`ClassList`]; `list` is `containers` or `substances`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClassListError {
    /// The list holds no name.
    #[error("{list} is empty")]
    Empty {
        /// Which list.
        list: &'static str,
    },
    /// The list holds a name twice.
    #[error("{list} lists a name twice")]
    Repeated {
        /// Which list.
        list: &'static str,
    },
    /// A name is empty or whitespace.
    #[error("{list}[{index}] is blank")]
    Blank {
        /// Which list.
        list: &'static str,
        /// Index of the blank name.
        index: usize,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combined_classes_round_trip_and_names_are_sorted() {
        let classes = ClassList::from_labels([
            ("pp", "water"),
            ("glass", "rice"),
            ("pp", "rice"),
            ("glass", "oil"),
        ]);
        assert_eq!(classes.containers, ["glass", "pp"]);
        assert_eq!(classes.substances, ["oil", "rice", "water"]);
        assert_eq!(classes.combined_len(), 6);
        for k in 0..6 {
            let (c, s) = classes.split(k);
            assert_eq!(classes.combined(c, s), k);
        }
        assert_eq!(classes.combined_name(5), "pp/water");
        assert!(classes.validate().is_ok());
        let twice = ClassList {
            containers: vec!["pp".into(), "pp".into()],
            substances: vec!["water".into()],
        };
        assert_eq!(
            twice.validate(),
            Err(ClassListError::Repeated { list: "containers" })
        );
    }
}
