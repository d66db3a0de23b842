//! `rpl-depth`: turns raw depth images (a ZED or the sim, metres, with the ZED's invalid-pixel
//! conventions) into the stacked observation a perceptive policy consumes (RPL paper: DFSV and
//! RSM). The core is pure and allocation-free per frame:
//!
//! - [`Preprocess`]: invalid pixels (NaN, +-inf) replaced as configured, depth clipped to
//!   `[near, far]`, downsampled by block mean or minimum (240 x 135 -> 48 x 27 by default), then
//!   left in metres or normalized to `[0, 1]`.
//! - [`Dfsv`]: per-camera scales `delta_i = 1 - sigmoid(-k (<v, n_i> - v_th))` from the latest
//!   velocity command and each camera's planar viewing direction `n_i`.
//! - [`Rsm`]: random side masking, for data collection only: per env a mode (none / small /
//!   large) drawn with per-terrain probabilities, masked columns on both sides filled with
//!   values uniform in `[near, far]`.
//!
//! - [`driver::DriverCore`]: the depth driver's checks and per-camera rate/latency statistics.
//! - [`zed`]: the ZED SDK backend's settings and frame conversion; `zed_sdk` (feature
//!   `zed-sdk`, only where the SDK is installed) reads the cameras through the SDK's C API.
//!
//! What it does not do: no DDS here (the `rpl-depth-preprocess` and `rpl-depth-driver` nodes
//! wrap it), no rendering.

pub mod driver;
pub mod node;
pub mod zed;
#[cfg(feature = "zed-sdk")]
pub mod zed_sdk;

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
}

/// What an invalid pixel becomes before clipping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Fill {
    /// The far plane (nothing seen).
    #[default]
    Far,
    /// The near plane.
    Near,
}

/// How a block of input pixels becomes one output pixel.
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
}

/// The preprocessing of one camera's image.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocess {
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
    /// Block reduction.
    #[serde(default)]
    pub downsample: Downsample,
    /// Output values.
    #[serde(default)]
    pub normalize: Normalize,
}

impl Validate for Preprocess {
    fn validate(&self) -> Result<(), KeyError> {
        if self.out_width == 0 || self.out_width > self.in_width {
            return Err(KeyError::new("out_width", "must be in 1..=in_width"));
        }
        if self.out_height == 0 || self.out_height > self.in_height {
            return Err(KeyError::new("out_height", "must be in 1..=in_height"));
        }
        if !(self.near.is_finite() && self.near >= 0.0) {
            return Err(KeyError::new("near", "must be >= 0"));
        }
        if !(self.far.is_finite() && self.far > self.near) {
            return Err(KeyError::new("far", "must be > near"));
        }
        Ok(())
    }
}

impl Preprocess {
    /// Values per output image.
    pub fn out_len(&self) -> usize {
        self.out_width * self.out_height
    }

    /// One pixel in metres in `[near, far]`: -inf (too close) reads near, +inf (too far) far,
    /// NaN as configured.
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

    /// `image` (`in_height` rows of `in_width`) into `out` (`out_height` x `out_width`), in
    /// metres (normalization is [`Preprocess::normalize_in_place`], after any masking).
    pub fn run(
        &self,
        camera: &str,
        image: &[f32],
        w: usize,
        h: usize,
        out: &mut [f32],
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
        let (ow, oh) = (self.out_width, self.out_height);
        for oy in 0..oh {
            let (y0, y1) = (oy * h / oh, ((oy + 1) * h / oh).max(oy * h / oh + 1));
            for ox in 0..ow {
                let (x0, x1) = (ox * w / ow, ((ox + 1) * w / ow).max(ox * w / ow + 1));
                let mut acc = match self.downsample {
                    Downsample::Mean => 0.0,
                    Downsample::Min => f32::INFINITY,
                };
                for y in y0..y1 {
                    for &d in &image[y * w + x0..y * w + x1] {
                        let d = self.clean(d);
                        acc = match self.downsample {
                            Downsample::Mean => acc + d,
                            Downsample::Min => acc.min(d),
                        };
                    }
                }
                out[oy * ow + ox] = match self.downsample {
                    Downsample::Mean => acc / ((y1 - y0) * (x1 - x0)) as f32,
                    Downsample::Min => acc,
                };
            }
        }
        Ok(())
    }

    /// Applies the configured normalization to an output image in metres.
    pub fn normalize_in_place(&self, out: &mut [f32]) {
        if self.normalize == Normalize::Unit {
            let span = self.far - self.near;
            out.iter_mut().for_each(|d| *d = (*d - self.near) / span);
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
