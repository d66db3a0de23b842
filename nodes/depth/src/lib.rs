//! `rpl-depth`: turns raw depth images (a ZED or the sim, metres, with the ZED's invalid-pixel
//! conventions) into the stacked observation a perceptive policy consumes (RPL paper: DFSV and
//! RSM). The core is pure and allocation-free per frame:
//!
//! - [`Preprocess`] (config) and [`Preprocessor`] (its buffers), one of two methods:
//!   - `block` (default): invalid pixels (NaN, +-inf) replaced as configured, depth clipped to
//!     `[near, far]`, downsampled by block mean or minimum (240 x 135 -> 48 x 27 by default),
//!     then left in metres or normalized to `[0, 1]` (or `centred`, `[-0.5, 0.5]`).
//!   - `rpl`: what RPL's released sim-to-sim image server (`ImageServer._post_process_frame`)
//!     feeds its released depth student: OpenCV's `cv2.resize(d, (w, h), INTER_CUBIC)` of the
//!     metric image ([`cubic::CubicResize`], OpenCV's own code reproduced bit for bit; any
//!     sizes), then clip to `[near, far]` (0.1, 2.0 m), then `(d - near) / (far - near) - 0.5`.
//!     Invalid pixels are replaced before the resize, where `0 * inf` would be NaN: +inf (a
//!     miss, as the sim's ray caster reports it) reads `miss_depth` (default 100 m, the released
//!     renderer's far plane, so it clips to `far`, +0.5), -inf reads `near` (-0.5), NaN
//!     `miss_depth` (`nan: far`) or `near` (`nan: near`). The released sim-to-sim never has
//!     invalid pixels (its renderer reads 100 m for a miss); these rules are for a ZED or this
//!     sim. At a non-integer ratio the cubic mixes neighbours with negative lobes, so a 100 m miss
//!     beside a hit rings: far on one side, near on the other; at the released 5x the weights are
//!     `(0, 1, 0, 0)` and each output is one pixel (`(5 r + 2, 5 c + 2)`).
//! - [`Dfsv`]: per-camera scales `delta_i = 1 - sigmoid(-k (<v, n_i> - v_th))` from the latest
//!   velocity command and each camera's planar viewing direction `n_i` (`block` only: RPL's
//!   released student applies DFSV inside its network, so [`node::DepthConfig`] refuses `dfsv`
//!   with `method: rpl` and publishes scales of 1).
//! - [`Rsm`]: random side masking, for data collection only: per env a mode (none / small /
//!   large) drawn with per-terrain probabilities, masked columns on both sides filled with
//!   values uniform in `[near, far]`.
//! - [`node::DepthCore`]: the node's core: pairs the cameras' frames, the capture delay
//!   (`delay_frames`; RPL's released server: 1 at 10 Hz, the first capture at once), DFSV, RSM.
//! - [`offline`]: the same preprocessing on `.npz` arrays (`rpl-depth-preprocess --offline`).
//! - [`driver::DriverCore`]: the depth driver's checks and per-camera rate/latency statistics.
//! - [`zed`]: the ZED SDK backend's settings and frame conversion; `zed_sdk` (feature
//!   `zed-sdk`, only where the SDK is installed) reads the cameras through the SDK's C API.
//!
//! What `rpl` is not: RPL's training chain (contract section 4.2), which the student was
//! distilled on, differs, and is for data collection later: training adds Gaussian noise
//! `N(d, (0.1 d)^2)` and 5 % dropout to -2.5 m and RSM at the native 240 x 135, then **clips
//! first** and resizes with torch's bicubic (`align_corners=False`, **`antialias=True`**, so
//! at 5x a wide low-pass filter, not a pixel sample), normalizes with **no re-clip** (the
//! bicubic overshoot is kept), and delays 2 captures from a ring of 4 filled with 1.05 m. Here
//! RSM (`collect` mode) masks the output image, after the resize. OpenCV's default
//! `cv2.resize` in the `opencv-python` wheels runs Intel IPP's cubic, whose weights are rounded
//! differently: the same at 5x, up to about 1e-5 of the depth range apart at other ratios
//! (see [`cubic`]).
//!
//! Nor does the crate do DDS (the `rpl-depth-preprocess` and `rpl-depth-driver` nodes wrap
//! it) or rendering.

pub mod cubic;
pub mod driver;
pub mod node;
pub mod node_loop;
pub mod offline;
pub mod zed;
#[cfg(feature = "zed-sdk")]
pub mod zed_sdk;

pub use cubic::CubicResize;
use rand::Rng;
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

/// Errors of the preprocessing.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DepthError {
    /// An image does not have the configured size.
    #[error("camera `{camera}`: image is {got_w}x{got_h}, expected {want_w}x{want_h}")]
    Size {
        /// The camera.
        camera: String,
        /// Columns received.
        got_w: usize,
        /// Rows received.
        got_h: usize,
        /// Columns configured.
        want_w: usize,
        /// Rows configured.
        want_h: usize,
    },
    /// The output buffer does not fit.
    #[error("output holds {got} values, {want} needed")]
    Buffer {
        /// Values in the buffer.
        got: usize,
        /// Values needed.
        want: usize,
    },
    /// A stage the configured method does not have.
    #[error("{what} needs `method: {needs}`")]
    Method {
        /// The stage asked for.
        what: &'static str,
        /// The method that has it.
        needs: &'static str,
    },
}

/// How an image is reduced to the policy's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Invalid pixels filled, clipped to `[near, far]`, then each block of input pixels reduced
    /// to one output pixel (`downsample`), then `normalize`.
    #[default]
    Block,
    /// RPL's released sim-to-sim (`ImageServer._post_process_frame`): invalid pixels filled
    /// (`nan`, `miss_depth`), OpenCV's `INTER_CUBIC` resize ([`cubic::CubicResize`]), clipped to
    /// `[near, far]`, normalized `(d - near) / (far - near) - 0.5` (`centred`).
    Rpl,
}

/// What NaN (no measurement) becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Fill {
    /// Nothing seen: the far plane (`block`), the miss depth (`rpl`, `miss_depth`).
    #[default]
    Far,
    /// The near plane.
    Near,
}

/// How a block of input pixels becomes one output pixel (method `block`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Downsample {
    /// The mean of the block.
    #[default]
    Mean,
    /// The nearest depth in the block (conservative for obstacles).
    Min,
}

/// The values the policy sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Normalize {
    /// Metres in `[near, far]`.
    #[default]
    Metres,
    /// `(d - near) / (far - near)`, in `[0, 1]`.
    Unit,
    /// `(d - near) / (far - near) - 0.5`, in `[-0.5, 0.5]` (RPL's; the only one of `rpl`;
    /// `centered` is read too).
    #[serde(alias = "centered")]
    Centred,
}

/// The depth a miss (+inf) reads before the `rpl` resize by default (m): the far plane of the
/// released sim-to-sim renderer (`zfar * extent` = 100 m), so a miss clips to `far`.
pub const DEFAULT_MISS_DEPTH: f32 = 100.0;

/// The preprocessing of one camera's image (the node's `depth.preprocess:`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocess {
    /// `block` (default) or `rpl`.
    #[serde(default)]
    pub method: Method,
    /// Input columns.
    pub in_width: usize,
    /// Input rows.
    pub in_height: usize,
    /// Output columns.
    pub out_width: usize,
    /// Output rows.
    pub out_height: usize,
    /// Near clip (m).
    pub near: f32,
    /// Far clip (m).
    pub far: f32,
    /// What NaN (no measurement) becomes.
    #[serde(default)]
    pub nan: Fill,
    /// Method `rpl`: the depth (m, `>= far`) +inf (a miss) and `nan: far` become before the
    /// resize; default [`DEFAULT_MISS_DEPTH`].
    #[serde(default)]
    pub miss_depth: Option<f32>,
    /// Method `block`: the block reduction (default `mean`).
    #[serde(default)]
    pub downsample: Option<Downsample>,
    /// Output values: method `block` any (default `metres`), method `rpl` only `centred` (its
    /// default).
    #[serde(default)]
    pub normalize: Option<Normalize>,
}

impl Validate for Preprocess {
    fn validate(&self) -> Result<(), KeyError> {
        match self.method {
            Method::Block => {
                if self.out_width == 0 || self.out_width > self.in_width {
                    return Err(KeyError::new("out_width", "must be in 1..=in_width"));
                }
                if self.out_height == 0 || self.out_height > self.in_height {
                    return Err(KeyError::new("out_height", "must be in 1..=in_height"));
                }
                if self.miss_depth.is_some() {
                    return Err(KeyError::new(
                        "miss_depth",
                        "only with `method: rpl` (`block` clips +inf to far)",
                    ));
                }
            }
            Method::Rpl => {
                for (key, v) in [
                    ("in_width", self.in_width),
                    ("in_height", self.in_height),
                    ("out_width", self.out_width),
                    ("out_height", self.out_height),
                ] {
                    if v == 0 {
                        return Err(KeyError::new(key, "must be >= 1"));
                    }
                }
                if self.downsample.is_some() {
                    return Err(KeyError::new(
                        "downsample",
                        "only with `method: block` (`rpl` resizes with OpenCV's INTER_CUBIC)",
                    ));
                }
                if self.normalize.is_some_and(|n| n != Normalize::Centred) {
                    return Err(KeyError::new(
                        "normalize",
                        "`method: rpl` normalizes as `centred`, (d - near) / (far - near) - 0.5",
                    ));
                }
            }
        }
        if !(self.near.is_finite() && self.near >= 0.0) {
            return Err(KeyError::new("near", "must be >= 0"));
        }
        if !(self.far.is_finite() && self.far > self.near) {
            return Err(KeyError::new("far", "must be > near"));
        }
        if let Some(m) = self.miss_depth
            && !(m.is_finite() && m >= self.far)
        {
            return Err(KeyError::new("miss_depth", "must be finite and >= far (m)"));
        }
        Ok(())
    }
}

impl Preprocess {
    /// Values per output image.
    pub fn out_len(&self) -> usize {
        self.out_width * self.out_height
    }

    /// The block reduction in effect (method `block`).
    pub fn downsample(&self) -> Downsample {
        self.downsample.unwrap_or_default()
    }

    /// The normalization in effect: `normalize`, else `metres` (`block`) or `centred` (`rpl`).
    pub fn normalization(&self) -> Normalize {
        match self.method {
            Method::Block => self.normalize.unwrap_or_default(),
            Method::Rpl => Normalize::Centred,
        }
    }

    /// The depth a miss (+inf) becomes before the `rpl` resize (m).
    pub fn miss_depth(&self) -> f32 {
        self.miss_depth.unwrap_or(DEFAULT_MISS_DEPTH)
    }

    /// Method `block`: one pixel in metres in `[near, far]`: -inf (too close) reads near, +inf
    /// (too far) far, NaN as configured.
    #[inline]
    pub fn clean(&self, d: f32) -> f32 {
        if d.is_nan() {
            match self.nan {
                Fill::Far => self.far,
                Fill::Near => self.near,
            }
        } else {
            d.clamp(self.near, self.far)
        }
    }

    /// Method `rpl`: one pixel before the resize, finite: +inf (a miss) reads
    /// [`Preprocess::miss_depth`], -inf (too close) `near`, NaN `miss_depth` (`nan: far`) or
    /// `near` (`nan: near`); a finite depth is kept as it is (the clip comes after the resize).
    #[inline]
    pub fn fill_invalid(&self, d: f32) -> f32 {
        if d.is_finite() {
            d
        } else if d.is_nan() {
            match self.nan {
                Fill::Far => self.miss_depth(),
                Fill::Near => self.near,
            }
        } else if d > 0.0 {
            self.miss_depth()
        } else {
            self.near
        }
    }

    /// `image` (`in_height` rows of `in_width`) into `out` (`out_height` x `out_width`), in
    /// metres in `[near, far]` (normalization is [`Preprocess::normalize_in_place`], after any
    /// masking). Method `rpl` needs buffers: this makes them per call; a per-frame path keeps
    /// a [`Preprocessor`].
    pub fn run(
        &self,
        camera: &str,
        image: &[f32],
        w: usize,
        h: usize,
        out: &mut [f32],
    ) -> Result<(), DepthError> {
        match self.method {
            Method::Block => self.run_block(camera, image, w, h, out),
            Method::Rpl => Preprocessor::new(self.clone()).run(camera, image, w, h, out),
        }
    }

    fn check(
        &self,
        camera: &str,
        image: &[f32],
        w: usize,
        h: usize,
        out: &[f32],
    ) -> Result<(), DepthError> {
        if (w, h) != (self.in_width, self.in_height) || image.len() != w * h {
            return Err(DepthError::Size {
                camera: camera.into(),
                got_w: w,
                got_h: image.len().checked_div(w).unwrap_or(0),
                want_w: self.in_width,
                want_h: self.in_height,
            });
        }
        if out.len() != self.out_len() {
            return Err(DepthError::Buffer { got: out.len(), want: self.out_len() });
        }
        Ok(())
    }

    fn run_block(
        &self,
        camera: &str,
        image: &[f32],
        w: usize,
        h: usize,
        out: &mut [f32],
    ) -> Result<(), DepthError> {
        self.check(camera, image, w, h, out)?;
        let (ow, oh) = (self.out_width, self.out_height);
        let down = self.downsample();
        for oy in 0..oh {
            let (y0, y1) = (oy * h / oh, ((oy + 1) * h / oh).max(oy * h / oh + 1));
            for ox in 0..ow {
                let (x0, x1) = (ox * w / ow, ((ox + 1) * w / ow).max(ox * w / ow + 1));
                let mut acc = match down {
                    Downsample::Mean => 0.0,
                    Downsample::Min => f32::INFINITY,
                };
                for y in y0..y1 {
                    for &d in &image[y * w + x0..y * w + x1] {
                        let d = self.clean(d);
                        acc = match down {
                            Downsample::Mean => acc + d,
                            Downsample::Min => acc.min(d),
                        };
                    }
                }
                out[oy * ow + ox] = match down {
                    Downsample::Mean => acc / ((y1 - y0) * (x1 - x0)) as f32,
                    Downsample::Min => acc,
                };
            }
        }
        Ok(())
    }

    /// Applies the normalization in effect ([`Preprocess::normalization`]) to an output image
    /// in metres.
    pub fn normalize_in_place(&self, out: &mut [f32]) {
        let span = self.far - self.near;
        match self.normalization() {
            Normalize::Metres => {}
            Normalize::Unit => out.iter_mut().for_each(|d| *d = (*d - self.near) / span),
            Normalize::Centred => {
                out.iter_mut().for_each(|d| *d = (*d - self.near) / span - 0.5);
            }
        }
    }
}

/// A [`Preprocess`] with the buffers its method needs, made in [`Preprocessor::new`]: running
/// it does not allocate (the node's per-frame path).
#[derive(Debug, Clone)]
pub struct Preprocessor {
    cfg: Preprocess,
    /// Method `rpl`: the resize and the input with its invalid pixels replaced.
    cubic: Option<(CubicResize, Vec<f32>)>,
}

impl Preprocessor {
    /// The buffers for `cfg` (validated by the caller's config loader).
    pub fn new(cfg: Preprocess) -> Preprocessor {
        let cubic = match cfg.method {
            Method::Block => None,
            Method::Rpl => {
                CubicResize::new(cfg.in_width, cfg.in_height, cfg.out_width, cfg.out_height)
                    .map(|c| (c, vec![0.0; cfg.in_width * cfg.in_height]))
            }
        };
        Preprocessor { cfg, cubic }
    }

    /// The configuration.
    pub fn config(&self) -> &Preprocess {
        &self.cfg
    }

    /// [`Preprocess::run`] without allocating: `out` in metres in `[near, far]`.
    pub fn run(
        &mut self,
        camera: &str,
        image: &[f32],
        w: usize,
        h: usize,
        out: &mut [f32],
    ) -> Result<(), DepthError> {
        match self.cfg.method {
            Method::Block => self.cfg.run_block(camera, image, w, h, out),
            Method::Rpl => {
                self.resize_unclipped(camera, image, w, h, out)?;
                let (near, far) = (self.cfg.near, self.cfg.far);
                out.iter_mut().for_each(|d| *d = d.clamp(near, far));
                Ok(())
            }
        }
    }

    /// Method `rpl`'s first two stages alone: invalid pixels replaced
    /// ([`Preprocess::fill_invalid`]) and the resize, in metres, not clipped (what
    /// `cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)` gives on the filled image).
    pub fn resize_unclipped(
        &mut self,
        camera: &str,
        image: &[f32],
        w: usize,
        h: usize,
        out: &mut [f32],
    ) -> Result<(), DepthError> {
        self.cfg.check(camera, image, w, h, out)?;
        let Some((cubic, filled)) = &mut self.cubic else {
            return Err(DepthError::Method { what: "the unclipped resize", needs: "rpl" });
        };
        for (f, &d) in filled.iter_mut().zip(image) {
            *f = self.cfg.fill_invalid(d);
        }
        if cubic.resize(filled, out) {
            Ok(())
        } else {
            Err(DepthError::Buffer { got: out.len(), want: self.cfg.out_len() })
        }
    }

    /// [`Preprocess::normalize_in_place`].
    pub fn normalize_in_place(&self, out: &mut [f32]) {
        self.cfg.normalize_in_place(out);
    }

    /// The buffers' addresses and capacities (for tests that they are never reallocated).
    #[cfg(test)]
    pub(crate) fn buffers(&self) -> Vec<(*const f32, usize)> {
        match &self.cubic {
            Some((c, f)) => vec![c.buffers(), (f.as_ptr(), f.capacity())],
            None => Vec::new(),
        }
    }
}

/// Depth feature scaling from the velocity command.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dfsv {
    /// Sharpness of the transition.
    pub k: f64,
    /// Velocity threshold (m/s).
    pub v_th: f64,
}

impl Validate for Dfsv {
    fn validate(&self) -> Result<(), KeyError> {
        if !(self.k.is_finite() && self.k > 0.0) {
            return Err(KeyError::new("k", "must be > 0"));
        }
        if !self.v_th.is_finite() {
            return Err(KeyError::new("v_th", "must be finite"));
        }
        Ok(())
    }
}

impl Dfsv {
    /// The scale of a camera viewing along `dir` (planar, robot frame; normalized here) under
    /// the planar velocity command `v`.
    pub fn scale(&self, v: [f64; 2], dir: [f64; 2]) -> f32 {
        let n = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
        let (nx, ny) = if n > 0.0 { (dir[0] / n, dir[1] / n) } else { (0.0, 0.0) };
        let dot = v[0] * nx + v[1] * ny;
        let sigmoid = |x: f64| 1.0 / (1.0 + (-x).exp());
        (1.0 - sigmoid(-self.k * (dot - self.v_th))) as f32
    }
}

/// A random side mask mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskMode {
    /// No mask.
    None,
    /// The small side masks.
    Small,
    /// The large side masks.
    Large,
}

/// Random side masking (data collection only).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rsm {
    /// Fraction of the width masked on each side in `small` mode.
    pub small: f64,
    /// Fraction of the width masked on each side in `large` mode.
    pub large: f64,
    /// Per terrain family: probabilities of none, small, large (sum 1).
    pub probabilities: std::collections::BTreeMap<String, [f64; 3]>,
}

impl Validate for Rsm {
    fn validate(&self) -> Result<(), KeyError> {
        for (key, v) in [("small", self.small), ("large", self.large)] {
            if !(0.0..0.5).contains(&v) {
                return Err(KeyError::new(key, "must be in [0, 0.5)"));
            }
        }
        for (terrain, p) in &self.probabilities {
            if p.iter().any(|v| !(0.0..=1.0).contains(v))
                || (p.iter().sum::<f64>() - 1.0).abs() > 1e-6
            {
                return Err(KeyError::new(
                    format!("probabilities.{terrain}"),
                    "must be three probabilities summing to 1",
                ));
            }
        }
        Ok(())
    }
}

impl Rsm {
    /// Draws a mode for an env on `terrain` (a terrain not listed is never masked).
    pub fn draw(&self, terrain: &str, rng: &mut impl Rng) -> MaskMode {
        let Some(p) = self.probabilities.get(terrain) else { return MaskMode::None };
        let u: f64 = rng.random();
        if u < p[0] {
            MaskMode::None
        } else if u < p[0] + p[1] {
            MaskMode::Small
        } else {
            MaskMode::Large
        }
    }

    /// Columns masked on each side of an image `width` wide in `mode`.
    pub fn columns(&self, mode: MaskMode, width: usize) -> usize {
        let f = match mode {
            MaskMode::None => 0.0,
            MaskMode::Small => self.small,
            MaskMode::Large => self.large,
        };
        (f * width as f64).round() as usize
    }

    /// Masks `image` (`width` columns, metres) in `mode`: the side columns get values uniform in
    /// `[near, far]`.
    pub fn apply(
        &self,
        mode: MaskMode,
        image: &mut [f32],
        width: usize,
        near: f32,
        far: f32,
        rng: &mut impl Rng,
    ) {
        let m = self.columns(mode, width).min(width / 2);
        if m == 0 {
            return;
        }
        for row in image.chunks_exact_mut(width) {
            for x in (0..m).chain(width - m..width) {
                row[x] = rng.random_range(near..=far);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rpl(w: usize, h: usize, ow: usize, oh: usize) -> Preprocess {
        Preprocess {
            method: Method::Rpl,
            in_width: w,
            in_height: h,
            out_width: ow,
            out_height: oh,
            near: 0.1,
            far: 2.0,
            nan: Fill::Far,
            miss_depth: None,
            downsample: None,
            normalize: None,
        }
    }

    /// RPL's normalization, written out.
    fn centred(d: f32) -> f32 {
        (d.clamp(0.1, 2.0) - 0.1) / (2.0f32 - 0.1) - 0.5
    }

    fn run(p: &Preprocess, img: &[f32]) -> Vec<f32> {
        let mut pre = Preprocessor::new(p.clone());
        let mut out = vec![0.0; p.out_len()];
        pre.run("front", img, p.in_width, p.in_height, &mut out).expect("run");
        pre.normalize_in_place(&mut out);
        out
    }

    #[test]
    fn rpl_halves_a_row_with_the_cubic_weights_then_clips_and_centres() {
        // 4 x 1 -> 2 x 1: f = 2 d + 0.5, so t = 1/2 and the weights are
        // (-3/32, 19/32, 19/32, -3/32); the taps -1 and 4 clamp to the edge pixels. Rows stay
        // (weights 0, 1, 0, 0). Dyadic values: every product and sum is exact.
        let p = rpl(4, 1, 2, 1);
        let [a, b, c, d] = [1.0f32, 0.5, 1.5, 1.75];
        let w = [-3.0 / 32.0, 19.0 / 32.0];
        let want0 = w[0] * a + w[1] * a + w[1] * b + w[0] * c;
        let want1 = w[0] * b + w[1] * c + w[1] * d + w[0] * d;
        assert_eq!((want0, want1), (0.65625, 1.71875));
        assert_eq!(run(&p, &[a, b, c, d]), [centred(want0), centred(want1)]);
        // The cubic overshoots a step; the clip after the resize holds it to [near, far].
        let mut pre = Preprocessor::new(p.clone());
        let mut raw = [0.0; 2];
        pre.resize_unclipped("front", &[2.0, 2.0, 0.1, 0.1], 4, 1, &mut raw).expect("resize");
        assert!(raw[0] > 2.1 && raw[1] < 0.0, "overshoot {raw:?}");
        assert_eq!(run(&p, &[2.0, 2.0, 0.1, 0.1]), [0.5, -0.5]);
        // 10 x 5 -> 2 x 1 (5x): each output is the source pixel (5 x + 2, 2).
        let img: Vec<f32> = (0..50).map(|i| 0.05 + 0.05 * i as f32).collect();
        assert_eq!(run(&rpl(10, 5, 2, 1), &img), [centred(img[22]), centred(img[27])]);
        // `Preprocess::run` gives the same, in metres.
        let mut m = [0.0; 2];
        rpl(10, 5, 2, 1).run("front", &img, 10, 5, &mut m).expect("run");
        assert_eq!(m, [img[22], img[27]]);
    }

    #[test]
    fn invalid_pixels_are_replaced_before_the_resize() {
        let p = rpl(4, 1, 2, 1);
        assert_eq!(p.fill_invalid(f32::INFINITY), DEFAULT_MISS_DEPTH);
        assert_eq!(p.fill_invalid(f32::NEG_INFINITY), 0.1);
        assert_eq!(p.fill_invalid(f32::NAN), DEFAULT_MISS_DEPTH);
        assert_eq!(p.fill_invalid(-0.3), -0.3, "finite depth is kept for the resize");
        assert_eq!(p.fill_invalid(7.0), 7.0);
        let near = Preprocess { nan: Fill::Near, miss_depth: Some(3.0), ..p.clone() };
        assert_eq!((near.fill_invalid(f32::NAN), near.fill_invalid(f32::INFINITY)), (0.1, 3.0));
        // A miss among hits: finite everywhere (0 * inf would be NaN), and the miss pulls the
        // output beside it up with the weight it has on it ...
        let img = [1.0, f32::INFINITY, 1.0, 1.0];
        let out = run(&p, &img);
        assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
        let mut raw = [0.0; 2];
        Preprocessor::new(p.clone())
            .resize_unclipped("front", &img, 4, 1, &mut raw)
            .expect("resize");
        assert_eq!(raw[0], (-3.0f32 / 32.0 + 19.0 / 32.0) + 19.0 / 32.0 * 100.0 - 3.0 / 32.0);
        // ... and rings the other one below near: at a non-integer ratio a 100 m miss beside
        // hits reads far on one side and near on the other (at 5x no output mixes pixels).
        assert!(raw[1] < 0.0);
        assert_eq!(out, [0.5, -0.5]);
        // At 5x a miss at a sampled pixel reads far (+0.5), too close near (-0.5), NaN as set.
        let q = rpl(10, 5, 2, 1);
        let mut img = vec![1.0f32; 50];
        img[22] = f32::INFINITY;
        img[27] = f32::NEG_INFINITY;
        assert_eq!(run(&q, &img), [0.5, -0.5]);
        img[22] = f32::NAN;
        assert_eq!(run(&q, &img), [0.5, -0.5]);
        assert_eq!(run(&Preprocess { nan: Fill::Near, ..q }, &img), [-0.5, -0.5]);
    }

    #[test]
    fn method_keys_are_checked_and_errors_name_them() {
        let key = |p: Preprocess| p.validate().map_err(|e| e.key);
        assert_eq!(key(rpl(240, 135, 48, 27)), Ok(()));
        assert_eq!(key(rpl(20, 10, 45, 30)), Ok(()), "rpl resizes up too");
        assert_eq!(key(rpl(20, 0, 4, 3)), Err("in_height".into()));
        assert_eq!(key(rpl(20, 10, 0, 3)), Err("out_width".into()));
        let down = Preprocess { downsample: Some(Downsample::Mean), ..rpl(20, 10, 4, 2) };
        assert_eq!(key(down), Err("downsample".into()));
        let unit = Preprocess { normalize: Some(Normalize::Unit), ..rpl(20, 10, 4, 2) };
        assert_eq!(key(unit), Err("normalize".into()));
        let c = Preprocess { normalize: Some(Normalize::Centred), ..rpl(20, 10, 4, 2) };
        assert_eq!(key(c), Ok(()));
        assert_eq!(
            key(Preprocess { miss_depth: Some(1.5), ..rpl(20, 10, 4, 2) }),
            Err("miss_depth".into())
        );
        let block = Preprocess { method: Method::Block, ..rpl(20, 10, 4, 2) };
        assert_eq!(key(block.clone()), Ok(()));
        assert_eq!(
            key(Preprocess { miss_depth: Some(100.0), ..block.clone() }),
            Err("miss_depth".into())
        );
        assert_eq!(key(Preprocess { out_width: 21, ..block }), Err("out_width".into()));
        // A block config written before `method` existed reads as before.
        let old: Preprocess = serde_yaml_ng::from_str(
            "{in_width: 10, in_height: 5, out_width: 2, out_height: 1, near: 0.3, far: 3.0, downsample: min, normalize: unit}",
        )
        .expect("parse");
        assert_eq!(
            (old.method, old.downsample(), old.normalization()),
            (Method::Block, Downsample::Min, Normalize::Unit)
        );
        let bad = serde_yaml_ng::from_str::<Preprocess>(
            "{in_width: 10, in_height: 5, out_width: 2, out_height: 1, near: 0.3, far: 3.0, method: bicubic}",
        );
        assert!(bad.is_err());
    }

    #[test]
    fn the_preprocessor_never_reallocates_its_buffers() {
        let p = rpl(240, 135, 50, 29);
        let mut pre = Preprocessor::new(p.clone());
        let before = pre.buffers();
        assert_eq!(before.len(), 2);
        let mut out = vec![0.0; p.out_len()];
        for k in 0..5 {
            let img: Vec<f32> =
                (0..240 * 135).map(|i| 0.05 + ((i + k) % 300) as f32 * 0.01).collect();
            pre.run("front", &img, 240, 135, &mut out).expect("run");
            pre.resize_unclipped("front", &img, 240, 135, &mut out).expect("resize");
        }
        assert_eq!(pre.buffers(), before);
        assert!(
            Preprocessor::new(Preprocess { method: Method::Block, ..rpl(240, 135, 48, 27) })
                .buffers()
                .is_empty()
        );
        let block = Preprocess { method: Method::Block, ..rpl(4, 1, 2, 1) };
        let err =
            Preprocessor::new(block).resize_unclipped("front", &[1.0; 4], 4, 1, &mut [0.0; 2]);
        assert_eq!(err, Err(DepthError::Method { what: "the unclipped resize", needs: "rpl" }));
    }
}
