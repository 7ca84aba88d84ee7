//! Pins the per-pour and per-trial seeds and the generator's first words: they decide which
//! simulated pours and trials the evaluations and generated datasets contain, so a change to
//! the mixing would silently change every results file. The values were computed with the
//! mixing code as it stood before the seed mixers were merged into `robocap::rng`.

use robocap::eval::owe_collect::world_seed;
use robocap::eval::pour_eval::pour_seed;
use robocap::rng::Rng;
use robocap::sim::dataset::trial_seed;
use robocap::sim::Substance;

/// `(seed, substance index, grams, repeat)` and the expected pour and world seeds.
const POURS: [(u64, usize, f64, u32, u64, u64); 4] = [
    (0, 0, 10.0, 1, 0x920E_5472_750B_43BF, 0x872F_79B0_3B28_8AFC),
    (42, 3, 25.5, 2, 0x6F8A_8B1A_DC49_0A80, 0xCC59_D3A7_081D_6DAB),
    (7, 8, 100.0, 5, 0xB7CA_1A73_DF4F_9C41, 0xF6AC_5AFA_40D0_F786),
    (
        u64::MAX,
        1,
        0.0,
        0,
        0xF5AF_D5C7_FE1A_C07B,
        0x9794_F478_D6F9_0BAB,
    ),
];

#[test]
fn pour_and_world_seeds_are_pinned() {
    for (seed, substance, grams, repeat, pour, world) in POURS {
        let substance = Substance::ALL[substance];
        assert_eq!(
            pour_seed(seed, substance, grams, repeat),
            pour,
            "pour_seed({seed}, {substance:?}, {grams}, {repeat})"
        );
        assert_eq!(
            world_seed(seed, substance, grams, repeat),
            world,
            "world_seed({seed}, {substance:?}, {grams}, {repeat})"
        );
    }
}

#[test]
fn trial_seeds_are_pinned() {
    assert_eq!(trial_seed(0, &[0, 0]), 0x93A9_BDB5_1E5D_5285);
    assert_eq!(trial_seed(42, &[3, 7]), 0xB568_BBD7_CE19_9849);
    assert_eq!(trial_seed(7, &[8, 2, 9]), 0x2F2C_1A9D_59ED_AD65);
    assert_eq!(trial_seed(1, &[]), 0x243F_6A88_85A3_08D2);
}

#[test]
fn generator_streams_are_pinned() {
    for (seed, words) in [
        (
            0u64,
            [
                0x5317_5D61_490B_23DFu64,
                0x61DA_6F3D_C380_D507,
                0x5C0F_DF91_EC9A_7BFC,
                0x02EE_BF8C_3BBE_5E1A,
            ],
        ),
        (
            42,
            [
                0xD076_4D4F_4476_689F,
                0x519E_4174_576F_3791,
                0xFBE0_7CFB_0C24_ED8C,
                0xB37D_9F60_0CD8_35B8,
            ],
        ),
    ] {
        let mut rng = Rng::seed_from_u64(seed);
        assert_eq!(words.map(|_| rng.next_u64()), words, "seed {seed}");
    }
}
