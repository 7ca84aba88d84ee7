//! Half-size weights (IEEE f16 or bfloat16) and the matrix-vector product that reads them.
//!
//! A batch-1 forward of the PWP is a chain of matrix-vector products that reads every weight
//! once, so its time is the time to stream the weights from wherever they sit. In f32 the
//! PWP's weights are 2.2 MB, as large as a core's L2; stored as 16-bit values they are half
//! that and stay in L2 between ticks. The arithmetic stays f32: each weight is widened to f32
//! as it is loaded and multiplied with an f32 input into f32 accumulators.
//!
//! [`matvec`] computes `y = W x + b` for a row-major `[rows, cols]` matrix of 16-bit weights.
//! Two kernels compute it, chosen once at run time ([`Kernel::detect`]):
//!
//! * x86_64 with AVX2, FMA (and F16C for f16): 4 rows at a time, 16 columns per step, the
//!   weights widened with `vcvtph2ps` (f16) or a 16-bit shift (bf16).
//! * Portable: the same arithmetic one lane at a time in plain Rust.
//!
//! Rows are stored padded with zero weights to a multiple of 16 columns ([`HalfMatrix::stride`]),
//! so both kernels run whole 16-column steps and no scalar tail (a software f16 conversion per
//! leftover column cost more than the rest of a row). Both follow one summation order, written
//! out in [`row_portable`]: two 8-lane accumulators fed by fused multiply-adds, columns
//! `16k + l` into the first and `16k + 8 + l` into the second, added lane by lane and reduced
//! pairwise (lanes `l` and `l + 4`, then `l` and `l + 2`, then 0 and 1), then the bias. So the
//! two kernels give bitwise the same result (the tests check it), and which one ran never
//! changes a prediction. The f32 path (faer) sums in another order, so f16 weights differ from
//! f32 weights by rounding and by order.

use half::{bf16, f16};
use serde::{Deserialize, Serialize};

/// Element type a model's weights are stored and run in (the model card's `weights_dtype`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightsDtype {
    /// 32-bit floats, multiplied by faer (every card written before the field existed).
    #[default]
    F32,
    /// IEEE 754 half precision: 10-bit mantissa, range about 6e-8..65504.
    F16,
    /// bfloat16: f32's range with a 7-bit mantissa.
    Bf16,
}

impl WeightsDtype {
    /// Whether this is [`WeightsDtype::F32`] (the card leaves the field out then).
    pub fn is_f32(&self) -> bool {
        *self == WeightsDtype::F32
    }

    /// `f32`, `f16` or `bf16`, as in the card.
    pub fn name(self) -> &'static str {
        match self {
            WeightsDtype::F32 => "f32",
            WeightsDtype::F16 => "f16",
            WeightsDtype::Bf16 => "bf16",
        }
    }

    /// Bytes per stored value.
    pub fn bytes(self) -> usize {
        match self {
            WeightsDtype::F32 => 4,
            WeightsDtype::F16 | WeightsDtype::Bf16 => 2,
        }
    }

    /// The 16-bit type, `None` for f32.
    pub fn half(self) -> Option<Half> {
        match self {
            WeightsDtype::F32 => None,
            WeightsDtype::F16 => Some(Half::F16),
            WeightsDtype::Bf16 => Some(Half::Bf16),
        }
    }

    /// `v` rounded to the nearest value of this type (ties to even), as f32; f32 is unchanged.
    pub fn round(self, v: f32) -> f32 {
        match self.half() {
            None => v,
            Some(h) => h.decode(h.encode(v)),
        }
    }
}

impl std::str::FromStr for WeightsDtype {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => Ok(WeightsDtype::F32),
            "f16" => Ok(WeightsDtype::F16),
            "bf16" => Ok(WeightsDtype::Bf16),
            other => Err(format!("`{other}`: expected f32, f16 or bf16")),
        }
    }
}

/// One of the two 16-bit float types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Half {
    /// IEEE 754 binary16.
    F16,
    /// bfloat16 (the upper half of an f32).
    Bf16,
}

impl Half {
    /// The bits of `v` rounded to this type (nearest, ties to even; out of f16's range: +-inf).
    #[inline]
    pub fn encode(self, v: f32) -> u16 {
        match self {
            Half::F16 => f16::from_f32(v).to_bits(),
            Half::Bf16 => bf16::from_f32(v).to_bits(),
        }
    }

    /// The f32 of these bits (exact: every f16 and bf16 value is an f32 value).
    #[inline]
    pub fn decode(self, bits: u16) -> f32 {
        match self {
            Half::F16 => f16::from_bits(bits).to_f32(),
            Half::Bf16 => bf16::from_bits(bits).to_f32(),
        }
    }
}

/// Columns of a padded row: a multiple of 16 (one step of both kernels).
pub fn padded(cols: usize) -> usize {
    cols.div_ceil(16) * 16
}

/// A row-major `[rows, cols]` matrix of 16-bit weights (PyTorch's `[out, in]` layout), each
/// row padded with zero weights to [`stride`](Self::stride) columns.
#[derive(Debug, Clone, PartialEq)]
pub struct HalfMatrix {
    half: Half,
    rows: usize,
    cols: usize,
    bits: Vec<u16>,
}

impl HalfMatrix {
    /// Rounds a row-major f32 matrix to `half`.
    ///
    /// # Panics
    /// When `values` does not hold `rows * cols` values.
    pub fn from_f32(half: Half, rows: usize, cols: usize, values: &[f32]) -> Self {
        assert_eq!(values.len(), rows * cols, "matrix length");
        let stride = padded(cols);
        let mut bits = vec![half.encode(0.0); rows * stride];
        if cols > 0 {
            for (dst, src) in bits.chunks_exact_mut(stride).zip(values.chunks_exact(cols)) {
                for (d, v) in dst.iter_mut().zip(src) {
                    *d = half.encode(*v);
                }
            }
        }
        HalfMatrix {
            half,
            rows,
            cols,
            bits,
        }
    }

    /// Its 16-bit type.
    pub fn half(&self) -> Half {
        self.half
    }

    /// Output features.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Input features.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Stored columns per row: `cols` rounded up to a multiple of 16, the padding zero
    /// weights. [`matvec`]'s input has this length.
    pub fn stride(&self) -> usize {
        padded(self.cols)
    }

    /// The stored bits, row after row, [`stride`](Self::stride) per row.
    pub fn bits(&self) -> &[u16] {
        &self.bits
    }
}

/// Which code computes [`matvec`]; made only by [`Kernel::detect`] (what this CPU can run) or
/// [`Kernel::portable`], so a SIMD kernel never runs on a CPU without its instructions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernel(KernelKind);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum KernelKind {
    Portable,
    /// AVX2 + FMA (+ F16C for f16), detected on this CPU.
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Kernel {
    /// The fastest kernel this CPU runs for `half`: AVX2 with FMA (and F16C for f16) on
    /// x86_64 where present, the portable one elsewhere.
    pub fn detect(half: Half) -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            let base = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
            let convert = match half {
                Half::F16 => is_x86_feature_detected!("f16c"),
                Half::Bf16 => true,
            };
            if base && convert {
                return Kernel(KernelKind::Avx2);
            }
        }
        let _ = half;
        Kernel(KernelKind::Portable)
    }

    /// The portable kernel (any CPU).
    pub fn portable() -> Kernel {
        Kernel(KernelKind::Portable)
    }

    /// `avx2+fma+f16c`, `avx2+fma` or `portable`, for reports.
    pub fn name(self, half: Half) -> &'static str {
        match (self.0, half) {
            (KernelKind::Portable, _) => "portable",
            #[cfg(target_arch = "x86_64")]
            (KernelKind::Avx2, Half::F16) => "avx2+fma+f16c",
            #[cfg(target_arch = "x86_64")]
            (KernelKind::Avx2, Half::Bf16) => "avx2+fma",
        }
    }
}

/// `y = W x + bias`: `y: [rows]`, `w: [rows, cols]`, `x: [stride]` (the values past `cols`
/// meet zero weights: keep them finite, e.g. zero), `bias: [rows]`. Allocates nothing.
/// `kernel` should have been detected for `w`'s type; a kernel detected for bf16 on a CPU
/// without F16C computes f16 with the portable code.
///
/// # Panics
/// When a slice's length differs from the matrix's shape.
#[track_caller]
pub fn matvec(kernel: Kernel, y: &mut [f32], w: &HalfMatrix, x: &[f32], bias: &[f32]) {
    let stride = w.stride();
    assert_eq!(y.len(), w.rows, "output length");
    assert_eq!(x.len(), stride, "input length (padded to a multiple of 16)");
    assert_eq!(bias.len(), w.rows, "bias length");
    match kernel.0 {
        #[cfg(target_arch = "x86_64")]
        KernelKind::Avx2 => match w.half {
            Half::F16 if std::arch::is_x86_feature_detected!("f16c") => {
                // SAFETY: a `Kernel` holds `Avx2` only when `detect` found AVX2 and FMA on
                // this CPU, and F16C was just checked (the detection is cached: a load and a
                // test); the lengths were checked above, as `avx2::matvec_f16` requires.
                unsafe { avx2::matvec_f16(y, &w.bits, x, bias) }
            }
            Half::Bf16 => {
                // SAFETY: a `Kernel` holds `Avx2` only when `detect` found AVX2 and FMA on
                // this CPU; the lengths were checked above, as `avx2::matvec_bf16` requires.
                unsafe { avx2::matvec_bf16(y, &w.bits, x, bias) }
            }
            Half::F16 => matvec_portable(y, w, x, bias),
        },
        KernelKind::Portable => matvec_portable(y, w, x, bias),
    }
}

fn matvec_portable(y: &mut [f32], w: &HalfMatrix, x: &[f32], bias: &[f32]) {
    let half = w.half;
    for ((y, row), b) in y.iter_mut().zip(w.bits.chunks_exact(w.stride())).zip(bias) {
        *y = row_portable(half, row, x) + b;
    }
}

/// One padded row's dot product in the summation order both kernels follow (module docs).
#[inline]
fn row_portable(half: Half, w: &[u16], x: &[f32]) -> f32 {
    let mut a = [0.0f32; 8];
    let mut b = [0.0f32; 8];
    for (w, x) in w.chunks_exact(16).zip(x.chunks_exact(16)) {
        for l in 0..8 {
            a[l] = half.decode(w[l]).mul_add(x[l], a[l]);
            b[l] = half.decode(w[8 + l]).mul_add(x[8 + l], b[l]);
        }
    }
    let s: [f32; 8] = std::array::from_fn(|l| a[l] + b[l]);
    let q: [f32; 4] = std::array::from_fn(|l| s[l] + s[l + 4]);
    (q[0] + q[2]) + (q[1] + q[3])
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The AVX2 kernels; callers guarantee the CPU features and the slice lengths.
    use std::arch::x86_64::*;

    /// 8 f16 weights at `p` widened to f32.
    ///
    /// # Safety
    /// F16C and AVX are present; `p..p + 8` is readable.
    #[inline]
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn load_f16(p: *const u16) -> __m256 {
        // SAFETY: the caller guarantees 8 readable u16 (16 bytes) at `p`; the load is
        // unaligned.
        unsafe { _mm256_cvtph_ps(_mm_loadu_si128(p.cast())) }
    }

    /// 8 bf16 weights at `p` widened to f32 (a bf16 is the upper 16 bits of its f32).
    ///
    /// # Safety
    /// AVX2 is present; `p..p + 8` is readable.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn load_bf16(p: *const u16) -> __m256 {
        // SAFETY: the caller guarantees 8 readable u16 (16 bytes) at `p`; the load is
        // unaligned.
        unsafe {
            let wide = _mm256_cvtepu16_epi32(_mm_loadu_si128(p.cast()));
            _mm256_castsi256_ps(_mm256_slli_epi32::<16>(wide))
        }
    }

    /// The pairwise reduction of the module docs: `(a + b)` lane by lane, then lanes `l` and
    /// `l + 4`, then `l` and `l + 2`, then 0 and 1. A macro, expanded inside the kernels'
    /// unsafe blocks, rather than a function: a safe `#[target_feature]` function needs
    /// Rust 1.86, and the workspace's rust-version is 1.85.
    macro_rules! reduce {
        ($a:expr, $b:expr) => {{
            let s = _mm256_add_ps($a, $b);
            let q = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s));
            let r = _mm_add_ps(q, _mm_movehl_ps(q, q));
            _mm_cvtss_f32(_mm_add_ss(r, _mm_shuffle_ps::<1>(r, r)))
        }};
    }

    macro_rules! kernel {
        ($name:ident, $features:literal, $load:ident) => {
            /// `y = W x + bias` for a row-major matrix of 16-bit weights, `x.len()` (a
            /// multiple of 16) columns a row.
            ///
            /// # Safety
            /// The CPU has the enabled features; `x.len() % 16 == 0`,
            /// `w.len() == y.len() * x.len()`, `bias.len() == y.len()`.
            #[target_feature(enable = $features)]
            pub(super) unsafe fn $name(y: &mut [f32], w: &[u16], x: &[f32], bias: &[f32]) {
                let rows = y.len();
                let stride = x.len();
                debug_assert!(stride % 16 == 0 && w.len() == rows * stride && bias.len() == rows);
                let xp = x.as_ptr();
                let mut o = 0;
                // Four rows at a time share each load of x.
                while o + 4 <= rows {
                    // SAFETY: rows o..o+4 lie inside `w` (o + 4 <= rows, w.len() = rows *
                    // stride), and every load reads 8 values at a column i + 8 <= stride of
                    // them and of x; the CPU features are the caller's guarantee.
                    let sums = unsafe {
                        let r: [*const u16; 4] =
                            std::array::from_fn(|k| w.as_ptr().add((o + k) * stride));
                        let mut a = [_mm256_setzero_ps(); 4];
                        let mut b = [_mm256_setzero_ps(); 4];
                        let mut i = 0;
                        while i < stride {
                            let xa = _mm256_loadu_ps(xp.add(i));
                            let xb = _mm256_loadu_ps(xp.add(i + 8));
                            for k in 0..4 {
                                a[k] = _mm256_fmadd_ps($load(r[k].add(i)), xa, a[k]);
                                b[k] = _mm256_fmadd_ps($load(r[k].add(i + 8)), xb, b[k]);
                            }
                            i += 16;
                        }
                        [
                            reduce!(a[0], b[0]),
                            reduce!(a[1], b[1]),
                            reduce!(a[2], b[2]),
                            reduce!(a[3], b[3]),
                        ]
                    };
                    for k in 0..4 {
                        y[o + k] = sums[k] + bias[o + k];
                    }
                    o += 4;
                }
                while o < rows {
                    // SAFETY: as above, for the one row `o < rows`.
                    let sum = unsafe {
                        let r = w.as_ptr().add(o * stride);
                        let mut a = _mm256_setzero_ps();
                        let mut b = _mm256_setzero_ps();
                        let mut i = 0;
                        while i < stride {
                            a = _mm256_fmadd_ps($load(r.add(i)), _mm256_loadu_ps(xp.add(i)), a);
                            b = _mm256_fmadd_ps(
                                $load(r.add(i + 8)),
                                _mm256_loadu_ps(xp.add(i + 8)),
                                b,
                            );
                            i += 16;
                        }
                        reduce!(a, b)
                    };
                    y[o] = sum + bias[o];
                    o += 1;
                }
            }
        };
    }

    kernel!(matvec_f16, "avx2,fma,f16c", load_f16);
    kernel!(matvec_bf16, "avx2,fma", load_bf16);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::testing::SmallRng;

    fn reference(w: &HalfMatrix, x: &[f32], bias: &[f32]) -> Vec<f64> {
        (0..w.rows)
            .map(|o| {
                let row = &w.bits[o * w.stride()..o * w.stride() + w.cols];
                row.iter()
                    .zip(x)
                    .map(|(b, x)| w.half.decode(*b) as f64 * *x as f64)
                    .sum::<f64>()
                    + bias[o] as f64
            })
            .collect()
    }

    /// Sizes across the kernel's edges: fewer than 8 columns, 8, 15/16/17, 24, the PWP's 311
    /// and 256, rows not a multiple of 4 (the PWP's head has 3).
    const SHAPES: [(usize, usize); 9] = [
        (1, 1),
        (3, 7),
        (4, 8),
        (5, 15),
        (7, 16),
        (9, 17),
        (13, 24),
        (256, 311),
        (3, 256),
    ];

    #[test]
    fn both_kernels_match_an_f64_reference_and_each_other_bitwise() {
        let mut rng = SmallRng(21);
        for half in [Half::F16, Half::Bf16] {
            let simd = Kernel::detect(half);
            println!("{half:?}: detected kernel {}", simd.name(half));
            for &(rows, cols) in &SHAPES {
                let values = rng.vec(rows * cols);
                let w = HalfMatrix::from_f32(half, rows, cols, &values);
                let mut x = rng.vec(cols);
                x.resize(w.stride(), 0.0);
                let bias = rng.vec(rows);
                let mut fast = vec![f32::NAN; rows];
                let mut slow = vec![f32::NAN; rows];
                matvec(simd, &mut fast, &w, &x, &bias);
                matvec(Kernel::portable(), &mut slow, &w, &x, &bias);
                let exact = reference(&w, &x, &bias);
                for o in 0..rows {
                    assert_eq!(
                        fast[o].to_bits(),
                        slow[o].to_bits(),
                        "{half:?} {rows}x{cols} row {o}: {} vs {}",
                        fast[o],
                        slow[o]
                    );
                    // f32 accumulation of `cols` products of magnitude <= 1.
                    let bound = 1e-6 * (cols as f64 + 1.0);
                    assert!(
                        (fast[o] as f64 - exact[o]).abs() <= bound,
                        "{half:?} {rows}x{cols} row {o}: {} vs {}",
                        fast[o],
                        exact[o]
                    );
                }
            }
        }
    }

    #[test]
    fn rounding_is_to_nearest_within_half_a_unit() {
        let mut rng = SmallRng(5);
        for v in rng.vec(1000) {
            let f = WeightsDtype::F16.round(v);
            let b = WeightsDtype::Bf16.round(v);
            // Relative half-ulp: 2^-11 (f16, normal range), 2^-8 (bf16).
            assert!((f - v).abs() <= v.abs() * 4.9e-4 + 3e-8, "{v} -> {f}");
            assert!((b - v).abs() <= v.abs() * 3.91e-3, "{v} -> {b}");
            assert_eq!(WeightsDtype::F32.round(v), v);
        }
        assert_eq!(
            WeightsDtype::F16.round(1.0 + 1.0 / 4096.0),
            1.0,
            "tie to even"
        );
        assert_eq!("bf16".parse::<WeightsDtype>(), Ok(WeightsDtype::Bf16));
        assert!("f8".parse::<WeightsDtype>().is_err());
    }
}
