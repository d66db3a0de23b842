//! The depth_preprocess node's pure core: camera images and velocity commands in, the stacked
//! [`DepthObservation`] out, with counters. No DDS; the binary feeds it.
//!
//! A capture is complete when every camera has delivered a frame since the last one (so front
//! and rear stay paired); an observation is then built, cameras in config order. With
//! `delay_frames: d` it holds capture `max(k - d, 0)` when capture `k` completes (RPL's
//! released server: `d = 1` at 10 Hz, a ring of 2, the very first capture published at once):
//! `source_stamps` are the capture stamps of the images in the observation, `header.stamp` the
//! newest stamp of capture `k` (when the observation was made). Frames in another encoding
//! than `32FC1`, big endian, with a row step that does not match, or of the wrong size are
//! rejected and counted, never stacked. Every buffer, the delay ring included, is made in
//! [`DepthCore::new`].
//!
//! With `preprocess.method: rpl` a `dfsv:` section is refused (RPL's student scales its depth
//! features inside the network) and every `dfsv_scales` entry is 1.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpl_msgs::{
    builtin_interfaces::Time,
    rpl_msgs::{DepthObservation, LocomotionCommand},
    sensor_msgs::Image,
};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::{Dfsv, MaskMode, Method, Preprocess, Preprocessor, Rsm};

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
    /// DFSV parameters; absent: every scale 1. Refused with `preprocess.method: rpl` (RPL's
    /// student applies DFSV inside its network).
    #[serde(default)]
    pub dfsv: Option<Dfsv>,
    /// Captures of delay: the observation published when capture `k` is complete holds
    /// capture `max(k - delay_frames, 0)` (a ring of `delay_frames + 1`; the first capture is
    /// published at once). RPL's released sim-to-sim server: 1 at 10 Hz.
    #[serde(default)]
    pub delay_frames: usize,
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

/// The largest `delay_frames` accepted.
pub const MAX_DELAY_FRAMES: usize = 64;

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
            if self.preprocess.method == Method::Rpl {
                return Err(KeyError::new(
                    "dfsv",
                    "not with `preprocess.method: rpl`: RPL's released student applies DFSV \
                     inside its network (from the velocity command in its observation), so \
                     scaling here would apply it twice; remove `dfsv` (the scales are then 1)",
                ));
            }
            d.validate().map_err(|e| e.under("dfsv"))?;
        }
        if self.delay_frames > MAX_DELAY_FRAMES {
            return Err(KeyError::new(
                "delay_frames",
                format!("at most {MAX_DELAY_FRAMES} (the ring is allocated up front)"),
            ));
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
    /// Restarts: a frame stamped before the last observation (a restarted sim or replay)
    /// empties the delay ring, so a new episode never sees the old one's captures.
    pub restarts: u64,
}

/// The core.
pub struct DepthCore {
    cfg: DepthConfig,
    pre: Preprocessor,
    fresh: Vec<bool>,
    /// Preprocessed images in metres: `delay_frames + 1` slots of camera-major images;
    /// capture `k` is written into slot `k % slots`.
    ring: Vec<f32>,
    /// Capture stamps, slot-major like `ring`.
    ring_stamps: Vec<Time>,
    /// Captures completed (all cameras fresh) so far.
    captures: u64,
    /// The newest capture stamp of the last observation (ns).
    last_built: Option<i64>,
    decoded: Vec<f32>,
    command: Option<(f64, [f64; 2])>,
    modes: Vec<MaskMode>,
    rng: ChaCha8Rng,
    out: DepthObservation,
    counters: Counters,
}

impl DepthCore {
    /// A core for `cfg` (validated by the caller's config loader); RSM modes are drawn once
    /// per camera here (one episode). Every buffer is made here.
    pub fn new(cfg: DepthConfig) -> DepthCore {
        let n = cfg.cameras.len();
        let len = cfg.preprocess.out_len();
        let slots = cfg.delay_frames + 1;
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
            pre: Preprocessor::new(cfg.preprocess.clone()),
            fresh: vec![false; n],
            ring: vec![0.0; slots * n * len],
            ring_stamps: vec![Time::default(); slots * n],
            captures: 0,
            last_built: None,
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

    fn slots(&self) -> usize {
        self.cfg.delay_frames + 1
    }

    /// A frame of camera `index` at `now` (s); returns the observation when every camera has a
    /// fresh frame (with `delay_frames`, one holding an earlier capture).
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
        let stamp = img.header.stamp.as_nanos();
        if self.last_built.is_some_and(|t| stamp < t) {
            self.captures = 0;
            self.fresh.fill(false);
            self.last_built = None;
            self.counters.restarts += 1;
        }
        let (len, n) = (p.out_len(), self.fresh.len());
        let cam = (self.captures % self.slots() as u64) as usize * n + index;
        let name = &self.cfg.cameras[index].name;
        let slot = &mut self.ring[cam * len..(cam + 1) * len];
        if self.pre.run(name, &self.decoded, w, h, slot).is_err() {
            self.counters.rejected += 1;
            return None;
        }
        if self.fresh[index] {
            self.counters.overwritten += 1;
        }
        self.fresh[index] = true;
        self.ring_stamps[cam] = img.header.stamp;
        self.counters.frames += 1;
        if !self.fresh.iter().all(|f| *f) {
            return None;
        }
        Some(self.build(now))
    }

    fn build(&mut self, now: f64) -> &DepthObservation {
        let p = &self.cfg.preprocess;
        let (len, n, slots) = (p.out_len(), self.fresh.len(), self.slots() as u64);
        let newest = (self.captures % slots) as usize * n;
        let shown = (self.captures.saturating_sub(self.cfg.delay_frames as u64) % slots) as usize;
        let shown = shown * n;
        let v = match self.command {
            Some((t, v)) if now - t <= self.cfg.command_timeout => v,
            _ => [0.0, 0.0],
        };
        for (i, cam) in self.cfg.cameras.iter().enumerate() {
            let dst = &mut self.out.data[i * len..(i + 1) * len];
            dst.copy_from_slice(&self.ring[(shown + i) * len..(shown + i + 1) * len]);
            if let Some(r) = &self.cfg.rsm {
                r.apply(self.modes[i], dst, p.out_width, p.near, p.far, &mut self.rng);
            }
            p.normalize_in_place(dst);
            self.out.dfsv_scales[i] =
                self.cfg.dfsv.as_ref().map_or(1.0, |d| d.scale(v, cam.direction));
            self.out.source_stamps[i] = self.ring_stamps[shown + i];
        }
        self.out.header.stamp = *self.ring_stamps[newest..newest + n]
            .iter()
            .max_by_key(|t| (t.sec, t.nanosec))
            .unwrap_or(&Time::default());
        self.fresh.iter_mut().for_each(|f| *f = false);
        self.captures += 1;
        self.last_built = Some(self.out.header.stamp.as_nanos());
        self.counters.observations += 1;
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use rpl_runtime::config::{self, Origin};

    use super::*;

    const RPL: &str = r#"
cameras:
  - {name: front, topic: /front/zed_node/depth/depth_registered, direction: [1.0, 0.0]}
  - {name: back, topic: /back/zed_node/depth/depth_registered, direction: [-1.0, 0.0]}
preprocess: {method: rpl, in_width: 10, in_height: 5, out_width: 2, out_height: 1, near: 0.1, far: 2.0}
"#;

    fn cfg(extra: &[&str]) -> Result<DepthConfig, String> {
        let o: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        config::from_str(RPL, Origin("test".into()), &o).map_err(|e| e.to_string())
    }

    /// A 10 x 5 frame of constant depth `d` (metres), captured at `sec` s.
    fn frame(d: f32, sec: i32) -> Image {
        Image {
            header: rpl_msgs::std_msgs::Header {
                stamp: Time { sec, nanosec: 0 },
                ..Default::default()
            },
            height: 5,
            width: 10,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: 40,
            data: (0..50).flat_map(|_| d.to_le_bytes()).collect(),
        }
    }

    fn centred(d: f32) -> f32 {
        (d - 0.1) / (2.0f32 - 0.1) - 0.5
    }

    /// Capture `k`: front `0.2 + 0.1 k` m at `10 k` s, back `1.2 + 0.1 k` m at `10 k + 1` s.
    fn capture(c: &mut DepthCore, k: i32) -> DepthObservation {
        let (f, b) = (0.2 + 0.1 * k as f32, 1.2 + 0.1 * k as f32);
        assert!(c.on_image(0, &frame(f, 10 * k), 0.0).is_none(), "waits for the back camera");
        c.on_image(1, &frame(b, 10 * k + 1), 0.0).expect("capture complete").clone()
    }

    fn shows(obs: &DepthObservation, k: i32) {
        let (f, b) = (0.2 + 0.1 * k as f32, 1.2 + 0.1 * k as f32);
        assert_eq!(obs.data, [centred(f), centred(f), centred(b), centred(b)], "capture {k}");
        let src: Vec<i32> = obs.source_stamps.iter().map(|t| t.sec).collect();
        assert_eq!(src, [10 * k, 10 * k + 1], "the stamps of the data shown");
    }

    #[test]
    fn one_frame_of_delay_publishes_the_first_capture_at_once_then_the_previous_one() {
        let mut c = DepthCore::new(cfg(&["delay_frames=1"]).expect("config"));
        for k in 0..6 {
            let obs = capture(&mut c, k);
            shows(&obs, (k - 1).max(0));
            assert_eq!(obs.header.stamp.sec, 10 * k + 1, "made at the newest capture");
            assert_eq!(obs.camera_names, ["front", "back"]);
            assert_eq!(obs.dfsv_scales, [1.0, 1.0]);
        }
        assert_eq!(c.counters().observations, 6);
    }

    #[test]
    fn a_restart_empties_the_delay_ring() {
        // Captures 0..4 with one frame of delay, then the sim restarts (stamps from 0 again):
        // the first observation after it holds the new capture 0, not the old capture 3.
        let mut c = DepthCore::new(cfg(&["delay_frames=1"]).expect("config"));
        for k in 0..4 {
            capture(&mut c, k);
        }
        let mut restarted = |k: i32, d: f32| {
            assert!(c.on_image(0, &frame(d, 10 * k), 0.0).is_none());
            c.on_image(1, &frame(d + 1.0, 10 * k + 1), 0.0).expect("capture").clone()
        };
        let obs = restarted(0, 0.55);
        assert_eq!(obs.data[0], centred(0.55), "the new episode's own first capture");
        assert_eq!(obs.source_stamps[0].sec, 0);
        let obs = restarted(1, 0.65);
        assert_eq!(obs.data[0], centred(0.55), "then one frame of delay again");
        assert_eq!(c.counters().restarts, 1);
    }

    #[test]
    fn longer_and_no_delays_hold_capture_k_minus_d() {
        for d in [0, 2, 3] {
            let mut c = DepthCore::new(cfg(&[&format!("delay_frames={d}")]).expect("config"));
            for k in 0..8 {
                shows(&capture(&mut c, k), (k - d).max(0));
            }
        }
        // A camera that sends twice before the other replaces its frame in the same capture.
        let mut c = DepthCore::new(cfg(&["delay_frames=1"]).expect("config"));
        capture(&mut c, 0);
        assert!(c.on_image(0, &frame(0.9, 5), 0.0).is_none());
        capture(&mut c, 1);
        assert_eq!(c.counters().overwritten, 1);
        shows(&capture(&mut c, 2), 1);
    }

    #[test]
    fn dfsv_is_refused_with_the_rpl_method_naming_the_key_and_why() {
        let err = cfg(&["dfsv={k: 10.0, v_th: 0.1}"]).expect_err("refused");
        assert!(err.contains("key `dfsv`") && err.contains("inside its network"), "{err}");
        // The block method keeps DFSV.
        let block = ["preprocess.method=block", "dfsv={k: 10.0, v_th: 0.1}"];
        assert!(cfg(&block).is_ok());
        let err = cfg(&["delay_frames=65"]).expect_err("too long");
        assert!(err.contains("key `delay_frames`"), "{err}");
        let err = cfg(&["preprocess.downsample=mean"]).expect_err("block only");
        assert!(err.contains("key `preprocess.downsample`"), "{err}");
    }

    #[test]
    fn no_buffer_is_reallocated_on_the_frame_path() {
        let mut c = DepthCore::new(cfg(&["delay_frames=2"]).expect("config"));
        let ptrs = |c: &DepthCore| {
            let mut v = vec![
                (c.ring.as_ptr(), c.ring.capacity()),
                (c.decoded.as_ptr(), c.decoded.capacity()),
                (c.out.data.as_ptr(), c.out.data.capacity()),
                (c.ring_stamps.as_ptr().cast(), c.ring_stamps.capacity()),
                (c.out.source_stamps.as_ptr().cast(), c.out.source_stamps.capacity()),
                (c.out.dfsv_scales.as_ptr(), c.out.dfsv_scales.capacity()),
            ];
            v.extend(c.pre.buffers());
            v
        };
        let before = ptrs(&c);
        for k in 0..10 {
            capture(&mut c, k);
        }
        assert_eq!(ptrs(&c), before);
        assert_eq!(c.ring.len(), 3 * 2 * 2, "delay + 1 slots of two 2 x 1 images");
    }
}
