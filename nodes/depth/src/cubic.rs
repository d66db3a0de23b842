//! OpenCV's bicubic resize of a single-channel `float32` image, reproduced operation for
//! operation: `cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)` (the generic path of
//! `modules/imgproc/src/resize.cpp`: `interpolateCubic`, `HResizeCubic`, `VResizeCubic` with
//! `VResizeCubicVec_32f`), which is what RPL's released sim-to-sim image server applies to its
//! 240 x 135 depth before clipping.
//!
//! - Coordinates: output pixel `d` samples source position `f = (d + 0.5) * scale - 0.5`, with
//!   `scale = 1 / (out / in)` in `f64` and `f` rounded to `f32`; `s = floor(f)`, `t = f - s`
//!   (in `f32`).
//! - Kernel: Keys' cubic with `A = -0.75` over the taps `s - 1 ..= s + 2`, the weights evaluated
//!   in `f32` exactly as OpenCV writes them (the last one is `1 - w0 - w1 - w2`).
//! - Border: a tap outside the image takes the nearest edge pixel (index clamping, OpenCV's
//!   replicate border for resize).
//! - Order: a horizontal pass over every source row the vertical pass needs, then the vertical
//!   pass; every sum in `f32` in OpenCV's order. The vertical sum is the one of OpenCV's 4-lane
//!   SIMD loop, `w0 r0 + (w1 r1 + (w2 r2 + w3 r3))` without fused multiply-add, for the first
//!   `out_width - out_width % 4` columns and the scalar `((w0 r0 + w1 r1) + w2 r2) + w3 r3`
//!   for the rest: the x86-64 SSE baseline build of the `opencv-python` wheels. Builds whose
//!   SIMD is wider or fuses (AArch64 NEON) round a few sums differently (about 1e-7 relative).
//!
//! What it is not: the default `cv2.resize` of the `opencv-python` wheels (x86-64, checked on
//! 4.10 to 4.13) hands a `float32` cubic resize to Intel IPP, whose weights are rounded
//! differently from OpenCV's own (a few to a few hundred ulp): at non-integer ratios the outputs
//! differ by up to about 1e-5 of the image's largest depth (3e-5 m on 0.05 to 3 m images,
//! 1.6e-5 after RPL's normalization), and IPP's code is closed and picked per CPU.
//! `cv2.ipp.setUseIPP(False)` gives OpenCV's own code, which this reproduces bit for bit. At an
//! integer ratio such as 240 x 135 -> 48 x 27 (5x) both sample one pixel (weights `0, 1, 0, 0`)
//! and agree exactly.
//! There is no antialiasing (unlike torch's `antialias=True` bicubic of RPL's training), and
//! the input must be finite: `0 * inf` is NaN, so invalid pixels are replaced first
//! ([`crate::Preprocess::fill_invalid`]).

/// The taps and weights of one output coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Taps {
    /// Source indices (clamped into the image).
    index: [usize; 4],
    /// Weights.
    weight: [f32; 4],
}

/// Lanes of OpenCV's vertical SIMD loop in the SSE baseline build.
const LANES: usize = 4;

/// OpenCV's `interpolateCubic`: the four weights at fractional offset `x` in `[0, 1)`.
#[inline]
fn weights(x: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let c0 = ((A * (x + 1.0) - 5.0 * A) * (x + 1.0) + 8.0 * A) * (x + 1.0) - 4.0 * A;
    let c1 = ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let c2 = ((A + 2.0) * (1.0 - x) - (A + 3.0)) * (1.0 - x) * (1.0 - x) + 1.0;
    let c3 = 1.0 - c0 - c1 - c2;
    [c0, c1, c2, c3]
}

/// The taps of every output coordinate along one axis (`n_in` source samples to `n_out`).
fn taps(n_in: usize, n_out: usize) -> Vec<Taps> {
    let scale = 1.0 / (n_out as f64 / n_in as f64);
    let last = n_in as i64 - 1;
    (0..n_out)
        .map(|d| {
            let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let s = f.floor();
            let t = f - s;
            let s = s as i64;
            Taps {
                index: [0, 1, 2, 3].map(|k| (s - 1 + k).clamp(0, last) as usize),
                weight: weights(t),
            }
        })
        .collect()
}

/// A bicubic resize from `in_width x in_height` to `out_width x out_height` (row-major `f32`),
/// its tables and its row buffer made in [`CubicResize::new`]: [`CubicResize::resize`] does not
/// allocate.
#[derive(Debug, Clone)]
pub struct CubicResize {
    in_width: usize,
    in_height: usize,
    out_width: usize,
    out_height: usize,
    x: Vec<Taps>,
    y: Vec<Taps>,
    /// Whether the vertical pass reads a source row.
    row_used: Vec<bool>,
    /// The horizontal pass: `in_height` rows of `out_width`.
    rows: Vec<f32>,
}

impl CubicResize {
    /// A resize between these sizes; `None` if a size is zero.
    pub fn new(
        in_width: usize,
        in_height: usize,
        out_width: usize,
        out_height: usize,
    ) -> Option<CubicResize> {
        if in_width == 0 || in_height == 0 || out_width == 0 || out_height == 0 {
            return None;
        }
        let y = taps(in_height, out_height);
        let mut row_used = vec![false; in_height];
        for t in &y {
            t.index.iter().for_each(|&r| row_used[r] = true);
        }
        Some(CubicResize {
            in_width,
            in_height,
            out_width,
            out_height,
            x: taps(in_width, out_width),
            y,
            row_used,
            rows: vec![0.0; in_height * out_width],
        })
    }

    /// Source columns and rows.
    pub fn in_size(&self) -> (usize, usize) {
        (self.in_width, self.in_height)
    }

    /// Output columns and rows.
    pub fn out_size(&self) -> (usize, usize) {
        (self.out_width, self.out_height)
    }

    /// Resizes `src` (`in_height` rows of `in_width`) into `dst` (`out_height` rows of
    /// `out_width`). `false`, and nothing written, if a slice has the wrong length.
    pub fn resize(&mut self, src: &[f32], dst: &mut [f32]) -> bool {
        let (iw, ow) = (self.in_width, self.out_width);
        if src.len() != iw * self.in_height || dst.len() != ow * self.out_height {
            return false;
        }
        for (r, (row, used)) in src.chunks_exact(iw).zip(&self.row_used).enumerate() {
            if !used {
                continue;
            }
            let out = &mut self.rows[r * ow..(r + 1) * ow];
            for (d, t) in out.iter_mut().zip(&self.x) {
                let [i0, i1, i2, i3] = t.index;
                let [a0, a1, a2, a3] = t.weight;
                *d = row[i0] * a0 + row[i1] * a1 + row[i2] * a2 + row[i3] * a3;
            }
        }
        let simd = ow - ow % LANES;
        for (out, t) in dst.chunks_exact_mut(ow).zip(&self.y) {
            let [s0, s1, s2, s3] = t.index.map(|r| &self.rows[r * ow..(r + 1) * ow]);
            let [b0, b1, b2, b3] = t.weight;
            for (x, d) in out.iter_mut().enumerate() {
                *d = if x < simd {
                    s0[x] * b0 + (s1[x] * b1 + (s2[x] * b2 + s3[x] * b3))
                } else {
                    s0[x] * b0 + s1[x] * b1 + s2[x] * b2 + s3[x] * b3
                };
            }
        }
        true
    }

    /// The buffers' addresses and capacities (for tests that they are never reallocated).
    #[cfg(test)]
    pub(crate) fn buffers(&self) -> (*const f32, usize) {
        (self.rows.as_ptr(), self.rows.capacity())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel as a function of the distance to the tap, in `f64`.
    fn keys(d: f64) -> f64 {
        let (a, d) = (-0.75, d.abs());
        if d < 1.0 {
            (a + 2.0) * d * d * d - (a + 3.0) * d * d + 1.0
        } else if d < 2.0 {
            a * d * d * d - 5.0 * a * d * d + 8.0 * a * d - 4.0 * a
        } else {
            0.0
        }
    }

    #[test]
    fn the_weights_are_keys_kernel_with_a_minus_three_quarters() {
        for i in 0..100 {
            let t = i as f32 / 100.0;
            let w = weights(t);
            let t = f64::from(t);
            for (k, d) in [1.0 + t, t, 1.0 - t, 2.0 - t].into_iter().enumerate() {
                assert!((f64::from(w[k]) - keys(d)).abs() < 1e-6, "t {t} tap {k}");
            }
        }
        assert_eq!(weights(0.0), [0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn five_times_down_samples_one_pixel_per_block() {
        // 240 -> 48: f = 5 d + 2 exactly, so each output is the source pixel (5 d + 2, 5 r + 2).
        let t = taps(240, 48);
        for (d, t) in t.iter().enumerate() {
            assert_eq!(t.weight, [0.0, 1.0, 0.0, 0.0]);
            assert_eq!(t.index[1], 5 * d + 2);
        }
        let src: Vec<f32> = (0..240 * 135).map(|i| (i % 977) as f32 * 0.003 + 0.1).collect();
        let mut c = CubicResize::new(240, 135, 48, 27).expect("sizes");
        let mut dst = vec![0.0; 48 * 27];
        assert!(c.resize(&src, &mut dst));
        for (i, v) in dst.iter().enumerate() {
            let (r, d) = (i / 48, i % 48);
            assert_eq!(*v, src[(5 * r + 2) * 240 + 5 * d + 2], "pixel {r} {d}");
        }
    }

    #[test]
    fn a_non_integer_ratio_uses_opencvs_coordinates_and_clamps_at_the_border() {
        // 10 -> 4: scale 2.5, f = 2.5 d + 0.75.
        let t = taps(10, 4);
        for (d, t) in t.iter().enumerate() {
            let f = 2.5 * d as f64 + 0.75;
            let s = f.floor() as i64;
            let want = [s - 1, s, s + 1, s + 2].map(|i| i.clamp(0, 9) as usize);
            assert_eq!(t.index, want, "output {d}");
            assert_eq!(t.weight, weights((f - f.floor()) as f32));
        }
        // The first output's first tap (-1) reads column 0.
        assert_eq!(t[0].index[0], 0);
        // Upsampling 3 -> 7: the taps run off both ends and clamp.
        let t = taps(3, 7);
        assert_eq!(t[0].index, [0, 0, 0, 1]);
        assert_eq!(t[6].index, [1, 2, 2, 2]);
    }

    /// The resize from its definition, in `f64`: the kernel at the distance of each clamped
    /// tap from the exact source position.
    fn reference(src: &[f32], (iw, ih): (usize, usize), (ow, oh): (usize, usize)) -> Vec<f64> {
        let axis = |n_in: usize, n_out: usize, d: usize| {
            let f = (d as f64 + 0.5) * (n_in as f64 / n_out as f64) - 0.5;
            let s = f.floor() as i64;
            (s - 1..=s + 2)
                .map(|i| (i.clamp(0, n_in as i64 - 1) as usize, keys(f - i as f64)))
                .collect::<Vec<_>>()
        };
        let mut out = Vec::with_capacity(ow * oh);
        for y in 0..oh {
            for x in 0..ow {
                let mut v = 0.0;
                for (r, wy) in axis(ih, oh, y) {
                    for (c, wx) in axis(iw, ow, x) {
                        v += wy * wx * f64::from(src[r * iw + c]);
                    }
                }
                out.push(v);
            }
        }
        out
    }

    #[test]
    fn general_ratios_match_the_definition_and_constants_stay_constant() {
        for (iw, ih, ow, oh) in [(240, 135, 50, 29), (31, 17, 45, 30), (7, 5, 3, 2), (1, 9, 4, 3)] {
            let mut c = CubicResize::new(iw, ih, ow, oh).expect("sizes");
            assert_eq!((c.in_size(), c.out_size()), ((iw, ih), (ow, oh)));
            let mut dst = vec![0.0; ow * oh];
            assert!(c.resize(&vec![1.25; iw * ih], &mut dst));
            assert!(dst.iter().all(|v| (v - 1.25).abs() < 1e-6), "{iw}x{ih} -> {ow}x{oh}");
            let src: Vec<f32> =
                (0..iw * ih).map(|i| 0.05 + 2.95 * ((i * 7919 % 1009) as f32 / 1009.0)).collect();
            assert!(c.resize(&src, &mut dst));
            let want = reference(&src, (iw, ih), (ow, oh));
            for (i, (v, w)) in dst.iter().zip(&want).enumerate() {
                // f32 rounding of the position (up to 240 / 2^24 px) and of the sums.
                assert!((f64::from(*v) - w).abs() < 1e-4, "{iw}x{ih} -> {ow}x{oh} [{i}]: {v} {w}");
            }
        }
        let mut c = CubicResize::new(4, 4, 2, 2).expect("sizes");
        assert!(!c.resize(&[0.0; 15], &mut [0.0; 4]), "short source");
        assert!(!c.resize(&[0.0; 16], &mut [0.0; 3]), "short destination");
        assert!(CubicResize::new(0, 4, 2, 2).is_none());
    }

    #[test]
    fn the_vertical_sum_follows_opencvs_simd_then_scalar_order() {
        // Rows chosen so the two orders of the vertical sum round differently: the first
        // out_width - out_width % 4 columns use the SIMD order, the rest the scalar order.
        let (iw, ih, ow, oh) = (5, 10, 5, 3);
        let mut c = CubicResize::new(iw, ih, ow, oh).expect("sizes");
        let src: Vec<f32> = (0..iw * ih).map(|i| 1.0 + (i as f32 * 0.7310586).sin()).collect();
        let mut dst = vec![0.0; ow * oh];
        assert!(c.resize(&src, &mut dst));
        // Same width in and out: the horizontal pass copies (weights 0, 1, 0, 0).
        for (r, t) in c.y.iter().enumerate() {
            let s = t.index.map(|i| &src[i * iw..(i + 1) * iw]);
            let b = t.weight;
            for x in 0..ow {
                let want = if x < 4 {
                    s[0][x] * b[0] + (s[1][x] * b[1] + (s[2][x] * b[2] + s[3][x] * b[3]))
                } else {
                    s[0][x] * b[0] + s[1][x] * b[1] + s[2][x] * b[2] + s[3][x] * b[3]
                };
                assert_eq!(dst[r * ow + x].to_bits(), want.to_bits(), "row {r} col {x}");
            }
        }
    }
}
