//! The ranges a trainer's settings must lie in, checked once for every trainer (PWP, BC,
//! classifier): what validation accepts must not overflow a step count, allocate without
//! bound or make a run that cannot learn. Every number is bounded above as well as below.

/// A setting outside its range; the message names the key and the range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} is {value}, must lie in {range}")]
pub struct OutOfRange {
    /// The setting, as in the TOML file.
    pub key: String,
    /// What was given, written out.
    pub value: String,
    /// The range, written out (`1..=100000`, `(0, 1]`).
    pub range: String,
}

/// A count in `min..=max`.
pub fn count(key: &str, value: usize, min: usize, max: usize) -> Result<(), OutOfRange> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(OutOfRange {
            key: key.to_owned(),
            value: value.to_string(),
            range: format!("{min}..={max}"),
        })
    }
}

/// Whether an end of an interval belongs to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// `[lo` or `hi]`.
    Closed,
    /// `(lo` or `hi)`.
    Open,
}

/// A finite number between `lo` and `hi`, each end closed or open.
pub fn real(key: &str, value: f64, lo: (f64, End), hi: (f64, End)) -> Result<(), OutOfRange> {
    let above = match lo.1 {
        End::Closed => value >= lo.0,
        End::Open => value > lo.0,
    };
    let below = match hi.1 {
        End::Closed => value <= hi.0,
        End::Open => value < hi.0,
    };
    if value.is_finite() && above && below {
        return Ok(());
    }
    let (l, h) = (
        if lo.1 == End::Closed { "[" } else { "(" },
        if hi.1 == End::Closed { "]" } else { ")" },
    );
    Err(OutOfRange {
        key: key.to_owned(),
        value: value.to_string(),
        range: format!("{l}{}, {}{h}", lo.0, hi.0),
    })
}

/// The settings every trainer shares, with the same ranges: `epochs` 1..=100000, `threads`
/// 1..=256, `lr` in (0, 1], `weight_decay` in [0, 1], `dropout` in [0, 1), `val_fraction` in
/// [0, 1).
pub fn common(
    epochs: usize,
    threads: usize,
    lr: f32,
    weight_decay: f32,
    dropout: f32,
    val_fraction: f64,
) -> Result<(), OutOfRange> {
    use End::{Closed, Open};
    count("epochs", epochs, 1, 100_000)?;
    count("threads", threads, 1, 256)?;
    real("lr", lr.into(), (0.0, Open), (1.0, Closed))?;
    real(
        "weight_decay",
        weight_decay.into(),
        (0.0, Closed),
        (1.0, Closed),
    )?;
    real("dropout", dropout.into(), (0.0, Closed), (1.0, Open))?;
    real("val_fraction", val_fraction, (0.0, Closed), (1.0, Open))
}

/// For the configs' tests: a change to a default config, and the key its error must name.
#[cfg(test)]
pub(crate) type Case<C> = (fn(&mut C), &'static str);

/// For the configs' tests: the default `C` passes `validate`, and each change in `cases`
/// makes it fail with a message that starts with the key named beside it.
#[cfg(test)]
pub(crate) fn assert_each_is_named<C: Default>(
    validate: fn(&C) -> Result<(), OutOfRange>,
    cases: &[Case<C>],
) {
    assert!(validate(&C::default()).is_ok(), "the defaults pass");
    for (change, key) in cases {
        let mut c = C::default();
        change(&mut c);
        let e = validate(&c).expect_err(key).to_string();
        assert!(e.starts_with(key), "{e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_say_which_key_and_which_range() {
        assert!(count("epochs", 0, 1, 10).is_err());
        let e = count("epochs", 1 << 40, 1, 100_000).unwrap_err();
        assert_eq!(
            e.to_string(),
            "epochs is 1099511627776, must lie in 1..=100000"
        );
        let e = real("lr", f64::NAN, (0.0, End::Open), (1.0, End::Closed)).unwrap_err();
        assert_eq!(e.to_string(), "lr is NaN, must lie in (0, 1]");
        assert!(real("dropout", 1.0, (0.0, End::Closed), (1.0, End::Open)).is_err());
        assert!(real("dropout", 0.0, (0.0, End::Closed), (1.0, End::Open)).is_ok());
        assert!(common(20, 2, 3e-4, 1e-3, 0.05, 0.2).is_ok());
        assert!(common(20, 2, 3e-4, 1e-3, 7.5, 0.2).is_err());
    }
}
