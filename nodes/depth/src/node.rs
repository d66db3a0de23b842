//! The depth_preprocess node's pure core: camera images and velocity commands in, the stacked
//! [`DepthObservation`] out, with counters. No DDS; the binary feeds it.
//!
//! An observation is published when every camera has delivered a frame since the last one
//! (so front and rear stay paired); its stamp is the newest capture stamp and
//! `source_stamps` keeps each camera's. Frames in another encoding than `32FC1`, big endian,
//! with a row step that does not match, or of the wrong size are rejected and counted, never
//! stacked.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{DepthObservation, LocomotionCommand},
    sensor_msgs::Image,
};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::{Dfsv, MaskMode, Preprocess, Rsm};

/// One camera.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Name in the observation (e.g. `front`).
    pub name: String,
    /// Image topic (e.g. `/front/zed_node/depth/depth_registered`).
    pub topic: String,
    /// Planar viewing direction in the robot frame (x forward, y left), for DFSV.
    pub direction: [f64; 2],
}

/// Whether RSM masks are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// On the robot and in evaluation: no masking.
    #[default]
    Deploy,
    /// Collecting training data: RSM on.
    Collect,
}

/// The node's `depth:` config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthConfig {
    /// Cameras in stacking order.
    pub cameras: Vec<CameraConfig>,
    /// Per-image preprocessing.
    pub preprocess: Preprocess,
    /// DFSV parameters; absent: every scale 1.
    #[serde(default)]
    pub dfsv: Option<Dfsv>,
    /// RSM parameters (used in `collect` mode).
    #[serde(default)]
    pub rsm: Option<Rsm>,
    /// `deploy` or `collect`.
    #[serde(default)]
    pub mode: Mode,
    /// Terrain family of this episode (selects the RSM probabilities).
    #[serde(default)]
    pub terrain: String,
    /// Seed of the RSM draws.
    #[serde(default)]
    pub seed: u64,
    /// Seconds without a velocity command after which DFSV uses zero velocity.
    #[serde(default = "default_command_timeout")]
    pub command_timeout: f64,
    /// Topic of the locomotion command.
    #[serde(default = "default_command_topic")]
    pub command_topic: String,
    /// Topic of the observation.
    #[serde(default = "default_output_topic")]
    pub output_topic: String,
}

fn default_command_timeout() -> f64 {
    0.5
}

fn default_command_topic() -> String {
    "/rpl/cmd/locomotion".into()
}

fn default_output_topic() -> String {
    "/rpl/perception".into()
}

impl Validate for DepthConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.cameras.is_empty() {
            return Err(KeyError::new("cameras", "at least one camera"));
        }
        for (i, c) in self.cameras.iter().enumerate() {
            if self.cameras[..i].iter().any(|o| o.name == c.name) {
                return Err(KeyError::new(format!("cameras[{i}].name"), "duplicate camera name"));
            }
            if !(c.direction.iter().all(|v| v.is_finite()) && c.direction.iter().any(|v| *v != 0.0))
            {
                return Err(KeyError::new(
                    format!("cameras[{i}].direction"),
                    "must be a non-zero vector",
                ));
            }
        }
        self.preprocess.validate().map_err(|e| e.under("preprocess"))?;
        if let Some(d) = &self.dfsv {
            d.validate().map_err(|e| e.under("dfsv"))?;
        }
        match (&self.rsm, self.mode) {
            (Some(r), _) => r.validate().map_err(|e| e.under("rsm"))?,
            (None, Mode::Collect) => return Err(KeyError::new("rsm", "collect mode needs rsm")),
            (None, Mode::Deploy) => {}
        }
        if !(self.command_timeout.is_finite() && self.command_timeout > 0.0) {
            return Err(KeyError::new("command_timeout", "must be > 0 s"));
        }
        Ok(())
    }
}

/// Why frames were refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames stacked.
    pub frames: u64,
    /// Observations built.
    pub observations: u64,
    /// Frames refused: encoding, endianness, step or size.
    pub rejected: u64,
    /// Frames replaced by a newer one of the same camera before the others arrived.
    pub overwritten: u64,
}

/// The core.
pub struct DepthCore {
    cfg: DepthConfig,
    fresh: Vec<bool>,
    stamps: Vec<Time>,
    /// Preprocessed images in metres, camera-major.
    images: Vec<f32>,
    decoded: Vec<f32>,
    command: Option<(f64, [f64; 2])>,
    modes: Vec<MaskMode>,
    rng: ChaCha8Rng,
    out: DepthObservation,
    counters: Counters,
}

impl DepthCore {
    /// A core for `cfg` (validated by the caller's config loader); RSM modes are drawn once
    /// per camera here (one episode).
    pub fn new(cfg: DepthConfig) -> DepthCore {
        let n = cfg.cameras.len();
        let len = cfg.preprocess.out_len();
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let modes = match (&cfg.rsm, cfg.mode) {
            (Some(r), Mode::Collect) => (0..n).map(|_| r.draw(&cfg.terrain, &mut rng)).collect(),
            _ => vec![MaskMode::None; n],
        };
        let out = DepthObservation {
            camera_names: cfg.cameras.iter().map(|c| c.name.clone()).collect(),
            source_stamps: vec![Time::default(); n],
            dfsv_scales: vec![1.0; n],
            height: cfg.preprocess.out_height as u32,
            width: cfg.preprocess.out_width as u32,
            near: cfg.preprocess.near,
            far: cfg.preprocess.far,
            data: vec![0.0; n * len],
            ..DepthObservation::default()
        };
        let pixels = cfg.preprocess.in_width * cfg.preprocess.in_height;
        DepthCore {
            fresh: vec![false; n],
            stamps: vec![Time::default(); n],
            images: vec![0.0; n * len],
            decoded: vec![0.0; pixels],
            command: None,
            modes,
            rng,
            out,
            counters: Counters::default(),
            cfg,
        }
    }

    /// The config.
    pub fn config(&self) -> &DepthConfig {
        &self.cfg
    }

    /// Counters so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The RSM mode of each camera this episode.
    pub fn modes(&self) -> &[MaskMode] {
        &self.modes
    }

    /// The latest velocity command, received at `now` (s).
    pub fn on_command(&mut self, cmd: &LocomotionCommand, now: f64) {
        let v =
            if cmd.mode == LocomotionCommand::MODE_WALK && cmd.vx.is_finite() && cmd.vy.is_finite()
            {
                [f64::from(cmd.vx), f64::from(cmd.vy)]
            } else {
                [0.0, 0.0]
            };
        self.command = Some((now, v));
    }

    /// A frame of camera `index` at `now` (s); returns the observation when every camera has a
    /// fresh frame.
    pub fn on_image(&mut self, index: usize, img: &Image, now: f64) -> Option<&DepthObservation> {
        let p = &self.cfg.preprocess;
        let (w, h) = (img.width as usize, img.height as usize);
        let ok = index < self.fresh.len()
            && img.encoding == "32FC1"
            && img.is_bigendian == 0
            && img.step as usize == w * 4
            && img.data.len() == w * h * 4
            && (w, h) == (p.in_width, p.in_height);
        if !ok {
            self.counters.rejected += 1;
            return None;
        }
        for (d, b) in self.decoded.iter_mut().zip(img.data.chunks_exact(4)) {
            *d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        let len = p.out_len();
        let name = &self.cfg.cameras[index].name;
        let slot = &mut self.images[index * len..(index + 1) * len];
        if p.run(name, &self.decoded, w, h, slot).is_err() {
            self.counters.rejected += 1;
            return None;
        }
        if self.fresh[index] {
            self.counters.overwritten += 1;
        }
        self.fresh[index] = true;
        self.stamps[index] = img.header.stamp;
        self.counters.frames += 1;
        if !self.fresh.iter().all(|f| *f) {
            return None;
        }
        Some(self.build(now))
    }

    fn build(&mut self, now: f64) -> &DepthObservation {
        let p = &self.cfg.preprocess;
        let len = p.out_len();
        let v = match self.command {
            Some((t, v)) if now - t <= self.cfg.command_timeout => v,
            _ => [0.0, 0.0],
        };
        for (i, cam) in self.cfg.cameras.iter().enumerate() {
            let dst = &mut self.out.data[i * len..(i + 1) * len];
            dst.copy_from_slice(&self.images[i * len..(i + 1) * len]);
            if let Some(r) = &self.cfg.rsm {
                r.apply(self.modes[i], dst, p.out_width, p.near, p.far, &mut self.rng);
            }
            p.normalize_in_place(dst);
            self.out.dfsv_scales[i] =
                self.cfg.dfsv.as_ref().map_or(1.0, |d| d.scale(v, cam.direction));
            self.out.source_stamps[i] = self.stamps[i];
        }
        self.out.header.stamp =
            *self.stamps.iter().max_by_key(|t| (t.sec, t.nanosec)).unwrap_or(&Time::default());
        self.fresh.iter_mut().for_each(|f| *f = false);
        self.counters.observations += 1;
        &self.out
    }
}
