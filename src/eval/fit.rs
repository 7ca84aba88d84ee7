//! Least-squares polynomial fits of degree 2 (calibration maps, overpour polynomials), and the
//! overpour polynomial with a linear flow term ([`fit_quadratic_flow`]).

/// Coefficients `[a, b, c]` of `y = a + b x + c x^2` minimizing the squared error over the
/// pairs `(xs[i], ys[i])`.
///
/// The normal equations are formed on centred and scaled `x` (so that grams in the hundreds
/// do not make them ill-conditioned), solved by Gaussian elimination with partial pivoting, and
/// the result is mapped back to powers of the original `x`. When the data cannot determine a
/// parabola (fewer than three distinct `x`), the fit drops to a line (`c = 0`) or to a
/// constant (`b = c = 0`), the least-squares answer of the lower degree. Without any pair
/// every coefficient is NaN.
///
/// # Panics
/// When `xs` and `ys` differ in length.
pub fn fit_quadratic(xs: &[f64], ys: &[f64]) -> [f64; 3] {
    assert_eq!(
        xs.len(),
        ys.len(),
        "fit_quadratic: xs and ys differ in length"
    );
    let n = xs.len();
    if n == 0 {
        return [f64::NAN; 3];
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let spread = xs.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max);
    if spread.is_nan() || spread <= 0.0 {
        return [ys.iter().sum::<f64>() / n as f64, 0.0, 0.0];
    }
    let scale = 1.0 / spread;
    // Fit y = p0 + p1 u + p2 u^2 with u = (x - mean) * scale in [-1, 1].
    for degree in (1..=2).rev() {
        let m = degree + 1;
        let mut ata = [[0.0f64; 3]; 3];
        let mut aty = [0.0f64; 3];
        for (&x, &y) in xs.iter().zip(ys) {
            let u = (x - mean) * scale;
            let pow = [1.0, u, u * u];
            for i in 0..m {
                aty[i] += pow[i] * y;
                for j in 0..m {
                    ata[i][j] += pow[i] * pow[j];
                }
            }
        }
        if let Some(p) = solve(ata, aty, m) {
            // Expand p0 + p1 s (x - mean) + p2 s^2 (x - mean)^2 into powers of x.
            let (p1, p2) = (p[1] * scale, p[2] * scale * scale);
            return [
                p[0] - p1 * mean + p2 * mean * mean,
                p1 - 2.0 * p2 * mean,
                p2,
            ];
        }
    }
    [ys.iter().sum::<f64>() / n as f64, 0.0, 0.0]
}

/// `a + b x + c x^2`.
#[inline]
pub fn eval_quadratic(coef: &[f64; 3], x: f64) -> f64 {
    coef[0] + x * (coef[1] + x * coef[2])
}

/// Coefficients `[c0, c1, c2, c3]` of `y = c0 + c1 x + c2 x^2 + c3 r` minimizing the squared
/// error over the triples `(xs[i], rs[i], ys[i])` (ordinary least squares; the overpour with a
/// flow term, `r` the flow at rotate-back).
///
/// As in [`fit_quadratic`], the normal equations are formed on centred and scaled `x` and `r`
/// and solved by Gaussian elimination with partial pivoting, and the result is mapped back to
/// the original variables. `None` when the data cannot determine all four coefficients: fewer
/// than four triples, fewer than three distinct `x`, a flow that never varies, or a singular
/// system (a flow that is a function of `x` alone).
///
/// # Panics
/// When the three slices differ in length.
pub fn fit_quadratic_flow(xs: &[f64], rs: &[f64], ys: &[f64]) -> Option<[f64; 4]> {
    assert!(
        xs.len() == ys.len() && rs.len() == ys.len(),
        "fit_quadratic_flow: xs, rs and ys differ in length"
    );
    let n = xs.len();
    if n < 4 {
        return None;
    }
    let centre = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / n as f64;
        let spread = v.iter().map(|a| (a - mean).abs()).fold(0.0, f64::max);
        (spread.is_finite() && spread > 0.0).then_some((mean, 1.0 / spread))
    };
    let (mx, sx) = centre(xs)?;
    let (mr, sr) = centre(rs)?;
    let mut ata = [[0.0f64; 4]; 4];
    let mut aty = [0.0f64; 4];
    for ((&x, &r), &y) in xs.iter().zip(rs).zip(ys) {
        let u = (x - mx) * sx;
        let v = (r - mr) * sr;
        let row = [1.0, u, u * u, v];
        for i in 0..4 {
            aty[i] += row[i] * y;
            for j in 0..4 {
                ata[i][j] += row[i] * row[j];
            }
        }
    }
    let p = solve(ata, aty, 4)?;
    // p0 + p1 s (x - mx) + p2 s^2 (x - mx)^2 + p3 t (r - mr), in powers of x and r.
    let (p1, p2, p3) = (p[1] * sx, p[2] * sx * sx, p[3] * sr);
    let c = [
        p[0] - p1 * mx + p2 * mx * mx - p3 * mr,
        p1 - 2.0 * p2 * mx,
        p2,
        p3,
    ];
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// `c0 + c1 x + c2 x^2 + c3 r`.
#[inline]
pub fn eval_quadratic_flow(coef: &[f64; 4], x: f64, r: f64) -> f64 {
    coef[0] + x * (coef[1] + x * coef[2]) + coef[3] * r
}

/// Solves the leading `m x m` system `a p = b` by Gaussian elimination with partial pivoting;
/// `None` when a pivot is negligible next to the matrix's largest entry (singular system).
fn solve<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N], m: usize) -> Option<[f64; N]> {
    let norm = a
        .iter()
        .take(m)
        .flat_map(|r| r[..m].iter())
        .fold(0.0f64, |acc, v| acc.max(v.abs()));
    let tiny = norm * 1e-12;
    for col in 0..m {
        let pivot = (col..m).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        let size = a[pivot][col].abs();
        if size.is_nan() || size <= tiny {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        let pivot_row = a[col];
        for row in col + 1..m {
            let f = a[row][col] / pivot_row[col];
            for (dst, src) in a[row][col..m].iter_mut().zip(&pivot_row[col..m]) {
                *dst -= f * src;
            }
            b[row] -= f * b[col];
        }
    }
    let mut p = [0.0f64; N];
    for row in (0..m).rev() {
        let s: f64 = (row + 1..m).map(|k| a[row][k] * p[k]).sum();
        p[row] = (b[row] - s) / a[row][row];
    }
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() <= tol, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn recovers_an_exact_quadratic() {
        let coef = [1.5, 0.9, 0.0015];
        let xs: Vec<f64> = (0..300).map(|i| i as f64 * 0.5).collect();
        let ys: Vec<f64> = xs.iter().map(|&x| eval_quadratic(&coef, x)).collect();
        close(fit_quadratic(&xs, &ys), coef, 1e-9);
    }

    #[test]
    fn recovers_a_quadratic_from_three_points_far_from_zero() {
        let coef = [-20.0, 3.0, -0.01];
        let xs = [1000.0, 1001.0, 1003.0];
        let ys: Vec<f64> = xs.iter().map(|&x| eval_quadratic(&coef, x)).collect();
        let fit = fit_quadratic(&xs, &ys);
        for &x in &xs {
            assert!((eval_quadratic(&fit, x) - eval_quadratic(&coef, x)).abs() < 1e-6);
        }
    }

    #[test]
    fn least_squares_of_noisy_line_is_the_line_through_the_mean() {
        // Symmetric residuals around y = 2 + x cancel in every normal equation.
        let xs = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0];
        let ys = [1.0, 3.0, 2.0, 4.0, 3.0, 5.0];
        close(fit_quadratic(&xs, &ys), [2.0, 1.0, 0.0], 1e-12);
    }

    #[test]
    fn recovers_an_exact_quadratic_with_a_flow_term() {
        let coef = [-3.0, 0.4, -0.002, 0.35];
        let (mut xs, mut rs, mut ys) = (vec![], vec![], vec![]);
        for i in 0..40 {
            let x = 30.0 + 2.5 * i as f64;
            // A flow that varies on its own, not as a function of x.
            let r = 40.0 + 25.0 * ((i * 7) % 11) as f64 / 10.0;
            xs.push(x);
            rs.push(r);
            ys.push(eval_quadratic_flow(&coef, x, r));
        }
        let fit = fit_quadratic_flow(&xs, &rs, &ys).unwrap();
        for i in 0..4 {
            assert!((fit[i] - coef[i]).abs() < 1e-7, "{fit:?} vs {coef:?}");
        }
        // A flow that never varies, or too few points: no fit.
        assert!(fit_quadratic_flow(&xs, &vec![50.0; xs.len()], &ys).is_none());
        assert!(fit_quadratic_flow(&xs[..3], &rs[..3], &ys[..3]).is_none());
        // A flow that is a function of x alone (r = 2 x): singular.
        let r2: Vec<f64> = xs.iter().map(|x| 2.0 * x).collect();
        assert!(fit_quadratic_flow(&xs, &r2, &ys).is_none());
    }

    #[test]
    fn degenerate_inputs_drop_degree() {
        // Two distinct x: the line through them.
        let fit = fit_quadratic(&[1.0, 1.0, 3.0], &[2.0, 2.0, 6.0]);
        close(fit, [0.0, 2.0, 0.0], 1e-12);
        // One distinct x: the mean.
        close(
            fit_quadratic(&[4.0, 4.0], &[1.0, 3.0]),
            [2.0, 0.0, 0.0],
            0.0,
        );
        assert!(fit_quadratic(&[], &[]).iter().all(|c| c.is_nan()));
    }
}
