//! The authors' preprocessing of the scale, applied to simulated readings so that they can be
//! compared with (and trained on like) the real recordings, whose `dataset.json` says: HX711
//! at 10 Hz interpolated onto the capacitance timestamps, an order-1 Butterworth low-pass run
//! forwards and backwards (scipy `filtfilt`, `Wn = 0.02`), and "momentum dips" removed with
//! `x[i] = x[i+100]` wherever `x[i] - x[i+100] >= 1`.

/// Linear interpolation of `(ts, ys)` (increasing `ts`) at each of `at`, held at the ends.
pub fn interpolate(ts: &[f64], ys: &[f64], at: &[f64]) -> Vec<f64> {
    assert_eq!(ts.len(), ys.len());
    let mut out = Vec::with_capacity(at.len());
    let mut j = 0;
    for &t in at {
        if ts.is_empty() {
            out.push(0.0);
            continue;
        }
        while j + 1 < ts.len() && ts[j + 1] <= t {
            j += 1;
        }
        let y = if t <= ts[0] {
            ys[0]
        } else if j + 1 >= ts.len() {
            ys[ts.len() - 1]
        } else {
            let f = (t - ts[j]) / (ts[j + 1] - ts[j]);
            ys[j] + f * (ys[j + 1] - ys[j])
        };
        out.push(y);
    }
    out
}

/// The value at each of `at` of the last sample at or before it (0 before the first).
pub fn hold(ts: &[f64], ys: &[f64], at: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(at.len());
    let mut j = 0;
    let mut cur = 0.0;
    for &t in at {
        while j < ts.len() && ts[j] <= t + 1e-9 {
            cur = ys[j];
            j += 1;
        }
        out.push(cur);
    }
    out
}

/// Coefficients `(b0, b1, a1)` of scipy's `butter(1, wn)` (bilinear transform, prewarped).
pub fn butter1(wn: f64) -> (f64, f64, f64) {
    let k = (std::f64::consts::FRAC_PI_2 * wn).tan();
    let b = k / (1.0 + k);
    (b, b, (k - 1.0) / (k + 1.0))
}

fn lfilter1(x: &[f64], (b0, b1, a1): (f64, f64, f64), zi: f64) -> Vec<f64> {
    // Direct form II transposed, as scipy's lfilter.
    let mut z = zi;
    x.iter()
        .map(|&v| {
            let y = b0 * v + z;
            z = b1 * v - a1 * y;
            y
        })
        .collect()
}

/// scipy's `filtfilt(b, a, x)` for an order-1 filter: odd extension of 3 samples at both
/// ends (`padlen = 3 * max(len(a), len(b)) = 6`), steady-state initial conditions scaled by
/// the first sample, forwards then backwards.
pub fn filtfilt1(x: &[f64], coef: (f64, f64, f64)) -> Vec<f64> {
    let n = x.len();
    let pad = 6usize;
    if n <= pad {
        return x.to_vec();
    }
    let (b0, b1, a1) = coef;
    // lfilter_zi for order 1: z such that a step of 1 stays at steady state.
    let zi = (b1 - a1 * b0) / (1.0 + a1);
    let mut ext = Vec::with_capacity(n + 2 * pad);
    for i in (1..=pad).rev() {
        ext.push(2.0 * x[0] - x[i]);
    }
    ext.extend_from_slice(x);
    for i in 1..=pad {
        ext.push(2.0 * x[n - 1] - x[n - 1 - i]);
    }
    let fwd = lfilter1(&ext, coef, zi * ext[0]);
    let rev: Vec<f64> = fwd.iter().rev().copied().collect();
    let back = lfilter1(&rev, coef, zi * rev[0]);
    back.iter().rev().skip(pad).take(n).copied().collect()
}

/// The authors' dip removal, in place, forwards.
pub fn remove_dips(x: &mut [f64], lag: usize, threshold_g: f64) {
    for i in 0..x.len().saturating_sub(lag) {
        if x[i] - x[i + lag] >= threshold_g {
            x[i] = x[i + lag];
        }
    }
}

/// The whole preprocessing: 10 Hz readings `(ts, ys)` to grams at each of `at` (100 Hz).
pub fn authors_weight(ts: &[f64], ys: &[f64], at: &[f64]) -> Vec<f64> {
    let x = interpolate(ts, ys, at);
    let mut y = filtfilt1(&x, butter1(0.02));
    remove_dips(&mut y, 100, 1.0);
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn butter_matches_scipy() {
        // scipy.signal.butter(1, 0.02): b = [0.03046875, 0.03046875], a = [1, -0.93906251]
        let (b0, b1, a1) = butter1(0.02);
        assert!((b0 - 0.030_468_747).abs() < 1e-8 && (b1 - b0).abs() < 1e-15);
        assert!((a1 + 0.939_062_505).abs() < 1e-8);
    }

    #[test]
    fn filtfilt_keeps_constants_and_is_zero_phase() {
        let c = vec![3.5; 500];
        let y = filtfilt1(&c, butter1(0.02));
        assert!(y.iter().all(|v| (v - 3.5).abs() < 1e-9));
        // A symmetric bump stays symmetric.
        let x: Vec<f64> = (0..401)
            .map(|i| (-((i as f64 - 200.0) / 20.0).powi(2)).exp())
            .collect();
        let y = filtfilt1(&x, butter1(0.05));
        let peak = y
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap()
            .0;
        assert_eq!(peak, 200);
    }

    #[test]
    fn interpolation_hold_and_dips() {
        let ts = [0.1, 0.2, 0.3];
        let ys = [1.0, 2.0, 4.0];
        let at = [0.0, 0.15, 0.25, 0.3, 0.5];
        assert_eq!(interpolate(&ts, &ys, &at), vec![1.0, 1.5, 3.0, 4.0, 4.0]);
        assert_eq!(hold(&ts, &ys, &at), vec![0.0, 1.0, 2.0, 4.0, 4.0]);
        let mut x = vec![5.0, 9.0, 5.0, 5.0];
        remove_dips(&mut x, 2, 1.0);
        assert_eq!(x, vec![5.0, 5.0, 5.0, 5.0]);
    }
}
