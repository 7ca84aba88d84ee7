//! The simulator against the authors' 40 real pours (skipped when the data is not there,
//! except under CI): the statistics `robocap sim compare` prints stay close per substance.

use robocap::dataset::Dataset;
use robocap::sim::compare::{compare, simulate_like, CompareConfig};
use std::path::{Path, PathBuf};

fn real_data() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ROBOCAP_REAL_DATA") {
        return Some(PathBuf::from(path));
    }
    let fallback = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/robocap-pours-2023");
    if fallback.join("dataset.json").is_file() {
        return Some(fallback);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "real dataset not found: set ROBOCAP_REAL_DATA"
    );
    eprintln!("SKIPPED: real dataset not found");
    None
}

#[test]
fn simulated_pours_match_the_real_ones_per_substance() {
    let Some(root) = real_data() else { return };
    let real = Dataset::load(&root).unwrap();
    let cfg = CompareConfig {
        trials: 4,
        ..CompareConfig::default()
    };
    let (sim, truth) = simulate_like(&real, &cfg).unwrap();
    assert_eq!(sim.trials.len(), 4 * real.substances().len());
    assert_eq!(truth.len(), sim.trials.len());
    let cmp = compare(&real, &sim, None, None, &cfg);
    for s in &cmp.substances {
        let (r, m) = (&s.real, &s.sim);
        let name = &s.substance;
        assert!(
            (r.onset_s.mean - m.onset_s.mean).abs() < 0.4,
            "{name}: onset real {} sim {}",
            r.onset_s.mean,
            m.onset_s.mean
        );
        assert!(
            (r.total_g.mean - m.total_g.mean).abs() < 3.0,
            "{name}: total real {} sim {}",
            r.total_g.mean,
            m.total_g.mean
        );
        let peak = m.peak_g_per_100ms.mean / r.peak_g_per_100ms.mean;
        assert!((0.75..1.25).contains(&peak), "{name}: peak ratio {peak}");
        for e in 0..10 {
            // Resting counts within a few percent of the change a full electrode shows.
            // Medians: one real vinegar pour had a wet cup outside.
            let (ra, sa) = (r.start_counts[e].median, m.start_counts[e].median);
            assert!(
                (ra - sa).abs() < 25.0,
                "{name} e{e}: at rest real {ra} sim {sa}"
            );
            let (rb, sb) = (r.max_counts[e].median, m.max_counts[e].median);
            assert!(
                (rb - sb).abs() < 45.0,
                "{name} e{e}: max real {rb} sim {sb}"
            );
        }
    }
    let text = cmp.render();
    assert!(text.contains("water") && text.contains("half-change"));
}
