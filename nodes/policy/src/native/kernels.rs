//! The native engine's compute kernels: a matrix product against weights packed once at load,
//! tuned for the few rows a policy step has (1-3 tokens, 2 cameras), and the small elementwise
//! and normalization loops around it.
//!
//! The product is compiled for AVX-512, AVX2 and NEON and picked at run time
//! (`multiversion`); every version multiplies and adds separately (no fused multiply-add) in the
//! same order, so results are bit-identical across CPUs.

use multiversion::multiversion;

/// Width of a packed weight panel (columns): two AVX-512 registers, four AVX2 or eight NEON.
pub const NR: usize = 32;

/// Most rows computed together (their accumulators stay in registers).
pub const MR: usize = 3;

/// Weights `b` (`k` x `n`, row-major) times `alpha`, packed into panels of [`NR`] columns: panel
/// `j` holds rows `0..k` of columns `j*NR..j*NR+NR`, zero padded past `n`.
pub fn pack_b(b: &[f32], k: usize, n: usize, alpha: f32) -> Vec<f32> {
    let panels = n.div_ceil(NR);
    let mut out = vec![0.0; panels * k * NR];
    for j in 0..panels {
        for p in 0..k {
            for c in 0..NR.min(n - j * NR) {
                out[(j * k + p) * NR + c] = alpha * b[p * n + j * NR + c];
            }
        }
    }
    out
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
    let mut i = 0;
    while i < m {
        let rows = (m - i).min(MR);
        let row = |r: usize| &a[(i + r) * k..(i + r + 1) * k];
        let c = &mut c[i * n..(i + rows) * n];
        match rows {
            3 => block::<3>(&Dense([row(0), row(1), row(2)]), k, packed, n, bias, c),
            2 => block::<2>(&Dense([row(0), row(1)]), k, packed, n, bias, c),
            _ => block::<1>(&Dense([row(0)]), k, packed, n, bias, c),
        }
        i += rows;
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
    let (m, k) = (bases.len(), offsets.len());
    let mut i = 0;
    while i < m {
        let rows = (m - i).min(MR);
        let b = |r: usize| bases[i + r] as usize;
        let c = &mut c[i * n..(i + rows) * n];
        match rows {
            3 => {
                block::<3>(&Patches { x, base: [b(0), b(1), b(2)], offsets }, k, packed, n, bias, c)
            }
            2 => block::<2>(&Patches { x, base: [b(0), b(1)], offsets }, k, packed, n, bias, c),
            _ => block::<1>(&Patches { x, base: [b(0)], offsets }, k, packed, n, bias, c),
        }
        i += rows;
    }
}

/// `R` rows of the product: each panel accumulates `R` x [`NR`] values in registers over `k`.
#[inline(always)]
fn block<const R: usize>(
    a: &impl Rows,
    k: usize,
    packed: &[f32],
    n: usize,
    bias: Option<&[f32]>,
    c: &mut [f32],
) {
    for (j, panel) in packed.chunks_exact(k * NR).enumerate() {
        let col = j * NR;
        let w = NR.min(n - col);
        let mut acc = [[0f32; NR]; R];
        if let Some(bias) = bias {
            for row in acc.iter_mut() {
                row[..w].copy_from_slice(&bias[col..col + w]);
            }
        }
        for (p, b) in panel.as_chunks::<NR>().0.iter().enumerate() {
            let x: [f32; R] = std::array::from_fn(|r| a.at(r, p));
            for r in 0..R {
                for e in 0..NR {
                    acc[r][e] += x[r] * b[e];
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            c[r * n + col..r * n + col + w].copy_from_slice(&row[..w]);
        }
    }
}

/// An activation applied elementwise after a product.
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
}

impl Act {
    /// Applies the activation in place.
    pub fn apply(self, x: &mut [f32]) {
        match self {
            Act::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
            Act::Elu(alpha) => x.iter_mut().for_each(|v| {
                if *v <= 0.0 {
                    *v = alpha * (v.exp() - 1.0)
                }
            }),
            Act::Tanh => x.iter_mut().for_each(|v| *v = v.tanh()),
            Act::Sigmoid => x.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp())),
        }
    }
}

/// Layer normalization of `rows` rows of width `d`: `(x - mean) / sqrt(var + eps) * g + b`.
pub fn layer_norm(x: &[f32], g: &[f32], b: &[f32], eps: f32, y: &mut [f32]) {
    let d = g.len();
    for (xr, yr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
        let mean = xr.iter().sum::<f32>() / d as f32;
        let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let inv = 1.0 / (var + eps).sqrt();
        for (((o, v), g), b) in yr.iter_mut().zip(xr).zip(g).zip(b) {
            *o = (v - mean) * inv * g + b;
        }
    }
}

/// Softmax along an axis of length `len` with `inner` elements between consecutive entries.
pub fn softmax(x: &[f32], len: usize, inner: usize, y: &mut [f32]) {
    let block = len * inner;
    for (xb, yb) in x.chunks_exact(block).zip(y.chunks_exact_mut(block)) {
        for i in 0..inner {
            let max = (0..len).map(|a| xb[a * inner + i]).fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for a in 0..len {
                let e = (xb[a * inner + i] - max).exp();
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
            let packed = pack_b(&b, k, n, 1.0);
            let mut c = vec![f32::NAN; m * n];
            gemm(&a, m, k, &packed, n, Some(&bias), &mut c);
            let want = reference(&a, &b, m, k, n);
            for (idx, (got, want)) in c.iter().zip(&want).enumerate() {
                let want = want + bias[idx % n] as f64;
                assert!((*got as f64 - want).abs() < 1e-4, "{m}x{k}x{n} [{idx}]: {got} vs {want}");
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
        gemm(&a, m, k, &pack_b(&b, k, n, 1.0), n, Some(&bias), &mut c);
        for i in 0..m {
            for j in 0..n {
                let mut acc = bias[j];
                for p in 0..k {
                    acc += a[i * k + p] * b[p * n + j];
                }
                assert_eq!(c[i * n + j].to_bits(), acc.to_bits(), "[{i}, {j}]");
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
        let (g, b) = (vec![1.0; 4], vec![0.0; 4]);
        layer_norm(&x, &g, &b, 0.0, &mut y);
        for r in y.chunks(4) {
            assert!(r.iter().sum::<f32>().abs() < 1e-5);
            assert!((r.iter().map(|v| v * v).sum::<f32>() / 4.0 - 1.0).abs() < 1e-4);
        }
    }
}
