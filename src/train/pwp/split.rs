//! Splits by whole trials, stratified by substance: a window of one pour never sits on both
//! sides of a split.

use crate::rng::Rng;
use std::collections::BTreeMap;

/// Trial indices grouped by substance row, each group shuffled by `rng`.
fn shuffled_groups(substances: &[usize], rng: &mut Rng) -> Vec<Vec<usize>> {
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, s) in substances.iter().enumerate() {
        groups.entry(*s).or_default().push(i);
    }
    groups
        .into_values()
        .map(|mut g| {
            rng.shuffle(&mut g);
            g
        })
        .collect()
}

/// Holds out `round(fraction * n)` trials of each substance (at least one when the substance has
/// two or more trials and `fraction > 0`). Returns (train, validation) trial indices, sorted.
pub fn holdout_split(
    substances: &[usize],
    fraction: f64,
    rng: &mut Rng,
) -> (Vec<usize>, Vec<usize>) {
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for g in shuffled_groups(substances, rng) {
        let mut k = (fraction * g.len() as f64).round() as usize;
        if fraction > 0.0 && g.len() >= 2 {
            k = k.clamp(1, g.len() - 1);
        }
        val.extend_from_slice(&g[..k]);
        train.extend_from_slice(&g[k..]);
    }
    train.sort_unstable();
    val.sort_unstable();
    (train, val)
}

/// `k` folds: each substance's trials dealt round-robin, so every fold holds out about `1/k` of
/// every substance. Returns the held-out indices of each fold, sorted.
pub fn stratified_folds(substances: &[usize], k: usize, rng: &mut Rng) -> Vec<Vec<usize>> {
    let mut folds = vec![Vec::new(); k];
    let mut next = 0;
    for g in shuffled_groups(substances, rng) {
        for i in g {
            folds[next % k].push(i);
            next += 1;
        }
    }
    folds.iter_mut().for_each(|f| f.sort_unstable());
    folds
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holdout_is_stratified_and_disjoint() {
        let subs: Vec<usize> = (0..40).map(|i| i / 8).collect();
        let (train, val) = holdout_split(&subs, 0.25, &mut Rng::seed_from_u64(1));
        assert_eq!(val.len(), 10);
        assert_eq!(train.len(), 30);
        for s in 0..5 {
            assert_eq!(val.iter().filter(|i| subs[**i] == s).count(), 2);
        }
        assert!(train.iter().all(|t| !val.contains(t)));
    }

    #[test]
    fn folds_cover_every_trial_once_and_balance_substances() {
        let subs: Vec<usize> = (0..40).map(|i| i / 8).collect();
        let folds = stratified_folds(&subs, 4, &mut Rng::seed_from_u64(2));
        let mut all: Vec<usize> = folds.concat();
        all.sort_unstable();
        assert_eq!(all, (0..40).collect::<Vec<_>>());
        for f in &folds {
            for s in 0..5 {
                assert_eq!(f.iter().filter(|i| subs[**i] == s).count(), 2);
            }
        }
    }
}
