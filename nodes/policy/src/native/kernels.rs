//! The native engine's compute kernels: a matrix product against weights packed once at load,
//! tuned for the few rows a policy step has (1 to a few dozen tokens, convolution positions),
//! and the elementwise, softmax and normalization loops around it.
//!
//! Each kernel is compiled for AVX-512, AVX2 and NEON and picked at run time (`multiversion`).
//! Every version multiplies and adds separately (no fused multiply-add) in the same order, sums
//! in a fixed lane order ([`sum_lanes`]), and computes e^x and erf from multiplies and adds
//! ([`exp`], [`erf`]: no libm), so results are bit-identical across CPUs. (`tanh` and `Pow`
//! with an exponent other than 2 still call libm.)

use multiversion::multiversion;

/// Width of a packed weight panel (columns): two AVX-512 registers, four AVX2 or eight NEON.
pub const NR: usize = 32;

/// Most rows computed together (their accumulators stay in registers; at 4 x [`NR`] they no
/// longer do, and the product is forty times slower).
pub const MR: usize = 3;

/// Width of the panels a run-time right-hand side is packed into ([`gemm16`]): one AVX-512
/// register, as attention's products are narrow (16 or 37 columns).
pub const NR16: usize = 16;

/// Weights `b` (`k` x `n`, row-major) times `alpha`, packed into panels of `w` ([`NR`] or
/// [`NR16`]) columns: panel `j` holds rows `0..k` of columns `j*w..j*w+w`, zero padded past
/// `n`.
pub fn pack_b(b: &[f32], k: usize, n: usize, alpha: f32, w: usize) -> Vec<f32> {
    pack_table(k, n, w).iter().map(|i| i.map_or(0.0, |i| alpha * b[i])).collect()
}

/// Where packing puts `b[p, col]` of a `k` x `n` matrix into panels of `w` columns, as a
/// gather table over the packed layout: entry `i` of the packed buffer reads `b[table[i]]`, or
/// `None` for padding.
pub fn pack_table(k: usize, n: usize, w: usize) -> Vec<Option<usize>> {
    let panels = n.div_ceil(w);
    let mut t = vec![None; panels * k * w];
    for j in 0..panels {
        for p in 0..k {
            for c in 0..w.min(n - j * w) {
                t[(j * k + p) * w + c] = Some(p * n + j * w + c);
            }
        }
    }
    t
}

/// Where a product's left-hand rows come from.
trait Rows {
    /// Element `p` of row `r` of the current block.
    fn at(&self, r: usize, p: usize) -> f32;
}

/// Dense rows of a row-major matrix.
struct Dense<'a, const R: usize>([&'a [f32]; R]);

impl<const R: usize> Rows for Dense<'_, R> {
    #[inline(always)]
    fn at(&self, r: usize, p: usize) -> f32 {
        self.0[r][p]
    }
}

/// Convolution patches read in place: row `r` is the patch at `base[r]`, element `p` at
/// `base[r] + offsets[p]` of the input.
struct Patches<'a, const R: usize> {
    x: &'a [f32],
    base: [usize; R],
    offsets: &'a [u32],
}

impl<const R: usize> Rows for Patches<'_, R> {
    #[inline(always)]
    fn at(&self, r: usize, p: usize) -> f32 {
        self.x[self.base[r] + self.offsets[p] as usize]
    }
}

/// `c[m x n] = a[m x k] * B (+ bias[n])` with `B` packed by [`pack_b`].
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
pub fn gemm(
    a: &[f32],
    m: usize,
    k: usize,
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    dense::<NR>(a, m, k, packed, n, bias, c)
}

/// [`gemm`] with panels of [`NR16`] columns ([`pack_b`] with that width): for narrow outputs
/// (16 columns or fewer) and the products of two run-time tensors (attention), whose
/// right-hand side is packed at run time (by a gather step). Same order of operations as
/// [`gemm`], so the same bits.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
pub fn gemm16(
    a: &[f32],
    m: usize,
    k: usize,
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    dense::<NR16>(a, m, k, packed, n, bias, c)
}

/// The panel width for `n` output columns: [`NR16`] when 16 or fewer, else [`NR`].
pub fn panel_width(n: usize) -> usize {
    if n <= NR16 { NR16 } else { NR }
}

#[inline(always)]
fn dense<const W: usize>(
    a: &[f32],
    m: usize,
    k: usize,
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    if m == 1 {
        return vector::<W>(a, k, packed, n, bias, c);
    }
    // Panel by panel, every row block against it: the panel stays in L1 across row blocks.
    for (j, panel) in packed.chunks_exact(k * W).enumerate() {
        let mut i = 0;
        while i < m {
            let rows = (m - i).min(MR);
            let row = |r: usize| &a[(i + r) * k..(i + r + 1) * k];
            let c = &mut c[i * n..(i + rows) * n];
            match rows {
                3 => tile::<3, W>(&Dense([row(0), row(1), row(2)]), panel, j, n, bias, c),
                2 => tile::<2, W>(&Dense([row(0), row(1)]), panel, j, n, bias, c),
                _ => tile::<1, W>(&Dense([row(0)]), panel, j, n, bias, c),
            }
            i += rows;
        }
    }
}

/// One row times the weights (an MLP layer at batch 1): memory bound, so four panels stream at
/// once (more loads in flight, eight accumulators). Each output is the bias plus the products
/// `a[p] * b[p]` added for p = 0, 1, ... in that order, as in [`tile`].
#[inline(always)]
fn vector<const W: usize>(
    a: &[f32],
    k: usize,
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    let a = &a[..k];
    let mut j = 0;
    let count = packed.len() / (k * W);
    while j < count {
        let take = if count - j >= 4 { 4 } else { 1 };
        let panel = |q: usize| packed[(j + q) * k * W..(j + q + 1) * k * W].as_chunks::<W>().0;
        let mut acc = [[0f32; W]; 4];
        if let Some(bias) = bias {
            for (q, row) in acc.iter_mut().enumerate().take(take) {
                let col = (j + q) * W;
                let w = W.min(n - col);
                row[..w].copy_from_slice(&bias[col..col + w]);
            }
        }
        if take == 4 {
            let (p0, p1, p2, p3) = (panel(0), panel(1), panel(2), panel(3));
            for ((((x, b0), b1), b2), b3) in a.iter().zip(p0).zip(p1).zip(p2).zip(p3) {
                for e in 0..W {
                    acc[0][e] += x * b0[e];
                    acc[1][e] += x * b1[e];
                    acc[2][e] += x * b2[e];
                    acc[3][e] += x * b3[e];
                }
            }
        } else {
            for (x, b) in a.iter().zip(panel(0)) {
                for e in 0..W {
                    acc[0][e] += x * b[e];
                }
            }
        }
        for (q, row) in acc.iter().enumerate().take(take) {
            let col = (j + q) * W;
            let w = W.min(n - col);
            if w == W {
                c[col..col + W].copy_from_slice(row);
            } else {
                c[col..col + w].copy_from_slice(&row[..w]);
            }
        }
        j += take;
    }
}

/// A convolution as a product, patches read in place (no im2col copy): output row `q` (one
/// output position) is the patch at `x[bases[q] + offsets[..]]`; `c[q x n]` (`n` = output
/// channels) with `B` the packed `[k x n]` transposed weights.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
pub fn conv_gemm(
    x: &[f32],
    bases: &[u32],
    offsets: &[u32],
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    patches::<NR>(x, bases, offsets, packed, n, bias, c)
}

/// [`conv_gemm`] with panels of [`NR16`] columns (16 output channels or fewer).
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
pub fn conv_gemm16(
    x: &[f32],
    bases: &[u32],
    offsets: &[u32],
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    patches::<NR16>(x, bases, offsets, packed, n, bias, c)
}

#[inline(always)]
fn patches<const W: usize>(
    x: &[f32],
    bases: &[u32],
    offsets: &[u32],
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    let (m, k) = (bases.len(), offsets.len());
    for (j, panel) in packed.chunks_exact(k * W).enumerate() {
        let mut i = 0;
        while i < m {
            let rows = (m - i).min(MR);
            let b = |r: usize| bases[i + r] as usize;
            let c = &mut c[i * n..(i + rows) * n];
            match rows {
                3 => {
                    let rows = Patches { x, base: [b(0), b(1), b(2)], offsets };
                    tile::<3, W>(&rows, panel, j, n, bias, c)
                }
                2 => {
                    tile::<2, W>(&Patches { x, base: [b(0), b(1)], offsets }, panel, j, n, bias, c)
                }
                _ => tile::<1, W>(&Patches { x, base: [b(0)], offsets }, panel, j, n, bias, c),
            }
            i += rows;
        }
    }
}

/// `R` rows of the product with panel `j` (`k` x `W`): `R` x `W` values accumulated in
/// registers over `k`, then written to columns `j*W..` of `c` (`R` rows of `n`).
#[inline(always)]
fn tile<const R: usize, const W: usize>(
    a: &impl Rows,
    panel: &[f32],
    j: usize,
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    let col = j * W;
    let w = W.min(n - col);
    let mut acc = [[0f32; W]; R];
    if let Some(bias) = bias {
        for row in acc.iter_mut() {
            if w == W {
                *row = bias[col..col + W].try_into().unwrap_or([0.0; W]);
            } else {
                row[..w].copy_from_slice(&bias[col..col + w]);
            }
        }
    }
    for (p, b) in panel.as_chunks::<W>().0.iter().enumerate() {
        let x: [f32; R] = std::array::from_fn(|r| a.at(r, p));
        for r in 0..R {
            for e in 0..W {
                acc[r][e] += x[r] * b[e];
            }
        }
    }
    for (r, row) in acc.iter().enumerate() {
        if w == W {
            c[r * n + col..r * n + col + W].copy_from_slice(row);
        } else {
            c[r * n + col..r * n + col + w].copy_from_slice(&row[..w]);
        }
    }
}

/// `out[i] = x[table[i]]`, 0 where the index is out of range ([`u32::MAX`] marks padding).
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
pub fn gather(x: &[f32], table: &[u32], out: &mut [f32]) {
    for (o, &i) in out.iter_mut().zip(table) {
        *o = x.get(i as usize).copied().unwrap_or(0.0);
    }
}

/// An elementwise function, applied after a product or as a step of its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Act {
    /// max(x, 0).
    Relu,
    /// x for x > 0, alpha (e^x - 1) otherwise.
    Elu(f32),
    /// tanh.
    Tanh,
    /// 1 / (1 + e^-x).
    Sigmoid,
    /// The error function ([`erf`]).
    Erf,
    /// e^x ([`exp`]).
    Exp,
    /// sqrt(x).
    Sqrt,
    /// -x.
    Neg,
    /// |x|.
    Abs,
    /// 1 / x.
    Reciprocal,
    /// x * x (`Pow` with the exponent 2).
    Square,
    /// 1 where x != 0, else 0 (`Cast` to bool; NaN is true).
    NonZero,
    /// Exact GELU as torch writes it: `(x * (erf(x / div) + add)) * mul`, the five operators of
    /// the decomposition in their order (div = sqrt 2, add = 1, mul = 0.5).
    Gelu {
        /// The divisor of x inside erf.
        div: f32,
        /// Added to erf.
        add: f32,
        /// The last factor.
        mul: f32,
    },
}

impl Act {
    /// Applies the activation in place.
    pub fn apply(self, x: &mut [f32]) {
        apply_act(self, x)
    }
}

/// [`Act::apply`], compiled per CPU so the loops vectorize. Each element is computed alone with
/// the same operations in the same order, so the bits do not depend on the version.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
fn apply_act(act: Act, x: &mut [f32]) {
    match act {
        Act::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
        Act::Elu(alpha) => x.iter_mut().for_each(|v| {
            let e = alpha * (exp(*v) - 1.0);
            if *v <= 0.0 {
                *v = e
            }
        }),
        Act::Tanh => x.iter_mut().for_each(|v| *v = v.tanh()),
        Act::Sigmoid => x.iter_mut().for_each(|v| *v = 1.0 / (1.0 + exp(-*v))),
        Act::Erf => x.iter_mut().for_each(|v| *v = erf(*v)),
        Act::Exp => x.iter_mut().for_each(|v| *v = exp(*v)),
        Act::Sqrt => x.iter_mut().for_each(|v| *v = v.sqrt()),
        Act::Neg => x.iter_mut().for_each(|v| *v = -*v),
        Act::Abs => x.iter_mut().for_each(|v| *v = v.abs()),
        Act::Reciprocal => x.iter_mut().for_each(|v| *v = 1.0 / *v),
        Act::Square => x.iter_mut().for_each(|v| *v *= *v),
        Act::NonZero => x.iter_mut().for_each(|v| *v = if *v != 0.0 { 1.0 } else { 0.0 }),
        Act::Gelu { div, add, mul } => {
            x.iter_mut().for_each(|v| *v = (*v * (erf(*v / div) + add)) * mul)
        }
    }
}

/// e^x from multiplies and adds only (no libm, no fused multiply-add), so every CPU gives the
/// same bits: x = n ln 2 + r with n rounded to nearest, Cephes' degree-6 polynomial for e^r
/// (relative error about 1e-7), times 2^n in two factors (so 2^128 and the subnormal range
/// work). Clamped to [-104, 89], where the result is 0 or infinite; NaN stays NaN.
#[inline(always)]
#[allow(clippy::excessive_precision)]
pub fn exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_375;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    let x = x.clamp(-104.0, 89.0);
    let t = x * std::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.987_569_15e-4_f32;
    let p = p * r + 1.398_199_95e-3;
    let p = p * r + 8.333_451_9e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_55e-1;
    let p = p * r + 5.000_000_1e-1;
    let y = (p * (r * r) + r) + 1.0;
    // n as an integer, read from t's mantissa (t - ROUND is exact): in [-150, 128]. For NaN it
    // is garbage, and y is NaN anyway. (No float-to-int conversion: it would not vectorize.)
    let k = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let k1 = k >> 1;
    y * pow2(k1) * pow2(k.wrapping_sub(k1))
}

/// 2^k for k in [-126, 127].
#[inline(always)]
fn pow2(k: i32) -> f32 {
    f32::from_bits((k.wrapping_add(127) as u32) << 23)
}

/// The error function from multiplies, adds and one division (no libm): the rational
/// approximation x P(x^2) / Q(x^2) of Eigen and TensorFlow on [-4, 4] (erf is +-1 in f32
/// beyond), max error 4.5e-7. NaN stays NaN.
#[inline(always)]
#[allow(clippy::excessive_precision)]
pub fn erf(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let p = -2.726_142_25e-10_f32;
    let p = p * x2 + 2.770_681_42e-08;
    let p = p * x2 + -2.101_024_02e-06;
    let p = p * x2 + -5.692_506_39e-05;
    let p = p * x2 + -7.349_906_30e-04;
    let p = p * x2 + -2.954_599_81e-03;
    let p = p * x2 + -1.609_603_33e-02;
    let q = -1.456_607_18e-05_f32;
    let q = q * x2 + -2.133_740_55e-04;
    let q = q * x2 + -1.682_826_97e-03;
    let q = q * x2 + -7.373_329_17e-03;
    let q = q * x2 + -1.426_473_91e-02;
    (x * p) / q
}

/// Sum in a fixed order whatever the CPU: 16 running lane sums (element `i` into lane
/// `i % 16`), then the lanes added pairwise (8 + 8, 4 + 4, ...). Vectorizes without changing a
/// bit.
#[inline(always)]
fn sum_lanes(x: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (chunks, rest) = x.as_chunks::<16>();
    for c in chunks {
        for e in 0..16 {
            acc[e] += c[e];
        }
    }
    for (a, v) in acc.iter_mut().zip(rest) {
        *a += v;
    }
    fold_lanes(acc)
}

/// The lanes of [`sum_lanes`] added pairwise.
#[inline(always)]
fn fold_lanes(mut acc: [f32; 16]) -> f32 {
    let mut w = 8;
    while w > 0 {
        for e in 0..w {
            acc[e] += acc[e + w];
        }
        w /= 2;
    }
    acc[0]
}

/// Layer normalization of rows of width `d` (`y` may not alias `x`):
/// `d = x - mean(x)`, `s = sqrt(mean(d * d) + eps)`, then `d / s` (`div`, as torch's
/// decomposition below opset 17 writes it) or `d * (1 / s)` (ONNX `LayerNormalization`),
/// times `g`, plus `b` (each when given). Means are [`sum_lanes`] divided by `d`.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
#[allow(clippy::too_many_arguments)]
pub fn layer_norm(
    x: &[f32],
    d: usize,
    g: Option<&[f32]>,
    b: Option<&[f32]>,
    eps: f32,
    div: bool,
    y: &mut [f32],
) {
    let n = d as f32;
    for (xr, yr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
        let mean = sum_lanes(xr) / n;
        for (o, v) in yr.iter_mut().zip(xr) {
            *o = v - mean;
        }
        let mut acc = [0f32; 16];
        let (chunks, rest) = yr.as_chunks::<16>();
        for c in chunks {
            for e in 0..16 {
                acc[e] += c[e] * c[e];
            }
        }
        for (a, v) in acc.iter_mut().zip(rest) {
            *a += v * v;
        }
        let s = (fold_lanes(acc) / n + eps).sqrt();
        if div {
            yr.iter_mut().for_each(|v| *v /= s);
        } else {
            let inv = 1.0 / s;
            yr.iter_mut().for_each(|v| *v *= inv);
        }
        if let Some(g) = g {
            yr.iter_mut().zip(g).for_each(|(v, g)| *v *= g);
        }
        if let Some(b) = b {
            yr.iter_mut().zip(b).for_each(|(v, b)| *v += b);
        }
    }
}

/// Softmax along an axis of length `len` with `inner` elements between consecutive entries:
/// `e = exp(x - max)` ([`exp`]), then `e * (1 / sum(e))` (the sum as [`sum_lanes`]) when
/// contiguous, `e / sum(e)` (a running sum) otherwise.
#[multiversion(targets(
    "x86_64+avx512f+avx512vl+avx512dq+avx512bw+avx2+fma",
    "x86_64+avx2+fma",
    "aarch64+neon"
))]
pub fn softmax(x: &[f32], len: usize, inner: usize, y: &mut [f32]) {
    let block = len * inner;
    if inner == 1 {
        // Row maxima subtracted row by row, then one flat pass of exp over every row (no
        // per-row tail for the expensive part), then the row sums and divisions.
        for (xr, yr) in x.chunks_exact(len).zip(y.chunks_exact_mut(len)) {
            // The maximum is exact in any order.
            let mut lanes = [f32::NEG_INFINITY; 16];
            let (chunks, rest) = xr.as_chunks::<16>();
            for c in chunks {
                for e in 0..16 {
                    lanes[e] = lanes[e].max(c[e]);
                }
            }
            for (l, v) in lanes.iter_mut().zip(rest) {
                *l = l.max(*v);
            }
            let mut w = 8;
            while w > 0 {
                for e in 0..w {
                    lanes[e] = lanes[e].max(lanes[e + w]);
                }
                w /= 2;
            }
            let max = lanes[0];
            for (o, v) in yr.iter_mut().zip(xr) {
                *o = v - max;
            }
        }
        let y = &mut y[..x.len() / len * len];
        y.iter_mut().for_each(|v| *v = exp(*v));
        for yr in y.chunks_exact_mut(len) {
            let inv = 1.0 / sum_lanes(yr);
            yr.iter_mut().for_each(|v| *v *= inv);
        }
        return;
    }
    for (xb, yb) in x.chunks_exact(block).zip(y.chunks_exact_mut(block)) {
        for i in 0..inner {
            let max = (0..len).map(|a| xb[a * inner + i]).fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for a in 0..len {
                let e = exp(xb[a * inner + i] - max);
                yb[a * inner + i] = e;
                sum += e;
            }
            for a in 0..len {
                yb[a * inner + i] /= sum;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a[i * k + p] as f64 * b[p * n + j] as f64).sum();
            }
        }
        c
    }

    #[test]
    fn gemm_matches_a_plain_product_for_every_block_shape() {
        // Row counts 1..9 hit every row block; column counts hit full, partial and padded panels.
        for (m, k, n) in
            [(1, 7, 5), (2, 33, 32), (3, 20, 70), (4, 9, 64), (5, 128, 129), (9, 3, 31)]
        {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 37 % 11) as f32 - 5.0) / 7.0).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 17 % 13) as f32 - 6.0) / 5.0).collect();
            let bias: Vec<f32> = (0..n).map(|j| j as f32 * 0.25).collect();
            for w in [NR, NR16] {
                let packed = pack_b(&b, k, n, 1.0, w);
                let mut c = vec![f32::NAN; m * n];
                if w == NR {
                    gemm(&a, m, k, &packed, n, Some(&bias), &mut c);
                } else {
                    gemm16(&a, m, k, &packed, n, Some(&bias), &mut c);
                }
                let want = reference(&a, &b, m, k, n);
                for (idx, (got, want)) in c.iter().zip(&want).enumerate() {
                    let want = want + bias[idx % n] as f64;
                    assert!(
                        (*got as f64 - want).abs() < 1e-4,
                        "{m}x{k}x{n} [{idx}]: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn gemm_sums_in_one_fixed_order() {
        // Every CPU version must give exactly the bits of this sequential f32 loop.
        let (m, k, n) = (5, 300, 70);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919 % 1000) as f32 - 500.0) / 333.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 104729 % 997) as f32 - 498.0) / 211.0).collect();
        let bias: Vec<f32> = (0..n).map(|j| j as f32 / 7.0).collect();
        let mut c = vec![0.0; m * n];
        let mut c16 = vec![0.0; m * n];
        gemm(&a, m, k, &pack_b(&b, k, n, 1.0, NR), n, Some(&bias), &mut c);
        gemm16(&a, m, k, &pack_b(&b, k, n, 1.0, NR16), n, Some(&bias), &mut c16);
        for i in 0..m {
            for j in 0..n {
                let mut acc = bias[j];
                for p in 0..k {
                    acc += a[i * k + p] * b[p * n + j];
                }
                assert_eq!(c[i * n + j].to_bits(), acc.to_bits(), "[{i}, {j}]");
                assert_eq!(c16[i * n + j].to_bits(), acc.to_bits(), "16 wide [{i}, {j}]");
            }
        }
    }

    #[test]
    fn softmax_and_layer_norm_are_normalized() {
        let x: Vec<f32> = (0..12).map(|i| i as f32 * 0.3 - 1.0).collect();
        let mut y = vec![0.0; 12];
        softmax(&x, 3, 2, &mut y); // shape [2, 3, 2], axis 1
        for blk in 0..2 {
            for i in 0..2 {
                let s: f32 = (0..3).map(|a| y[blk * 6 + a * 2 + i]).sum();
                assert!((s - 1.0).abs() < 1e-6);
            }
        }
        softmax(&x, 4, 1, &mut y); // shape [3, 4], last axis
        for r in y.chunks(4) {
            assert!((r.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            assert!(r.windows(2).all(|w| w[0] < w[1]), "{r:?}");
        }
        for div in [false, true] {
            layer_norm(&x, 4, None, None, 0.0, div, &mut y);
            for r in y.chunks(4) {
                assert!(r.iter().sum::<f32>().abs() < 1e-5);
                assert!((r.iter().map(|v| v * v).sum::<f32>() / 4.0 - 1.0).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn layer_norm_computes_the_documented_order() {
        // 37 rows of 64 (the RPL student's tokens): every CPU version must give the bits of
        // this scalar loop.
        let (rows, d) = (37, 64);
        let x: Vec<f32> =
            (0..rows * d).map(|i| ((i * 7919 % 1000) as f32 - 480.0) / 97.0).collect();
        let g: Vec<f32> = (0..d).map(|i| 1.0 + i as f32 / 50.0).collect();
        let b: Vec<f32> = (0..d).map(|i| i as f32 / 70.0 - 0.4).collect();
        for div in [false, true] {
            let mut y = vec![0.0; rows * d];
            layer_norm(&x, d, Some(&g), Some(&b), 1e-5, div, &mut y);
            for (xr, yr) in x.chunks(d).zip(y.chunks(d)) {
                let mean = sum_lanes(xr) / d as f32;
                let dev: Vec<f32> = xr.iter().map(|v| v - mean).collect();
                let sq: Vec<f32> = dev.iter().map(|v| v * v).collect();
                let s = (sum_lanes(&sq) / d as f32 + 1e-5).sqrt();
                for i in 0..d {
                    let n = if div { dev[i] / s } else { dev[i] * (1.0 / s) };
                    assert_eq!(yr[i].to_bits(), (n * g[i] + b[i]).to_bits(), "div {div} [{i}]");
                }
            }
        }
    }

    #[test]
    fn sum_lanes_is_lane_sums_added_pairwise() {
        let x: Vec<f32> = (0..37).map(|i| 1.0 + i as f32 * 1e-7).collect();
        let mut lanes = [0f32; 16];
        for (i, v) in x.iter().enumerate() {
            lanes[i % 16] += v;
        }
        let mut want = lanes;
        for w in [8, 4, 2, 1] {
            for e in 0..w {
                want[e] += want[e + w];
            }
        }
        assert_eq!(sum_lanes(&x).to_bits(), want[0].to_bits());
    }

    /// erf by Simpson's rule on 2/sqrt(pi) e^(-t^2), in f64.
    fn erf_ref(x: f64) -> f64 {
        let n = 20_000;
        let h = x / n as f64;
        let f = |t: f64| (-t * t).exp();
        let mut s = f(0.0) + f(x);
        for i in 1..n {
            s += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0 * 2.0 / std::f64::consts::PI.sqrt()
    }

    #[test]
    fn exp_and_erf_are_accurate() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -87.0 + i as f32 * (175.5 / 200_000.0);
            let (got, want) = (f64::from(exp(x)), f64::from(x).exp());
            worst = worst.max((got - want).abs() / want);
        }
        assert!(worst < 3e-7, "exp: relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-200.0), 0.0);
        assert_eq!(exp(100.0), f32::INFINITY);
        assert!(exp(f32::NAN).is_nan());
        assert!(exp(-100.0) > 0.0, "the subnormal range is kept");
        let mut worst = 0.0f64;
        for i in 0..=2000 {
            let x = -5.0 + i as f32 * 0.005;
            worst = worst.max((f64::from(erf(x)) - erf_ref(f64::from(x))).abs());
        }
        assert!(worst < 5e-7, "erf: absolute error {worst:e}");
        assert_eq!(erf(0.0), 0.0);
        assert_eq!(erf(-1.5), -erf(1.5));
        assert!(erf(f32::NAN).is_nan());
    }

    #[test]
    fn activations_give_the_bits_of_their_scalar_form() {
        // `Act::apply` runs the vectorized version this CPU picks; the scalar forms below are
        // compiled for the baseline target. Same bits, element by element.
        let x: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) / 61.0).collect();
        type Scalar = fn(f32) -> f32;
        let scalar: [(Act, Scalar); 5] = [
            (Act::Elu(1.0), |v| if v <= 0.0 { exp(v) - 1.0 } else { v }),
            (Act::Sigmoid, |v| 1.0 / (1.0 + exp(-v))),
            (Act::Erf, erf),
            (Act::Exp, exp),
            (Act::Gelu { div: std::f32::consts::SQRT_2, add: 1.0, mul: 0.5 }, |v| {
                (v * (erf(v / std::f32::consts::SQRT_2) + 1.0)) * 0.5
            }),
        ];
        for (act, f) in scalar {
            let mut y = x.clone();
            act.apply(&mut y);
            for (a, v) in y.iter().zip(&x) {
                assert_eq!(a.to_bits(), f(*v).to_bits(), "{act:?}({v})");
            }
        }
    }
}
