//! The depth driver's pure core: frames from a depth source (the ZED ROS 2 wrapper's topics, the
//! sim, or `rpl-mcap play` of a recording, which all publish the same topics; or the ZED SDK,
//! [`crate::zed`]) checked and relayed per camera with capture stamps, with rate and latency
//! statistics; and each camera's calibration (`sensor_msgs/CameraInfo`) beside its frames.
//!
//! A frame is forwarded when it is a well-formed 32FC1 image whose capture stamp is newer than
//! the camera's last one; otherwise it is refused and counted (a stamp going backwards is a
//! replayed or reordered frame, never forwarded twice). A camera_info is forwarded when it
//! describes a usable pinhole camera ([`CameraInfo::is_usable`]) of the size of the camera's
//! frames (once one has come) and is not older than the last one forwarded.

use rpl_msgs::sensor_msgs::{CameraInfo, Image};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

use crate::zed::ZedSdkCamera;

/// One camera of the driver.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverCamera {
    /// Name (e.g. `front`).
    pub name: String,
    /// The topic its frames come from (e.g. `/front/zed_node/depth/depth_registered`); or
    /// none, with `zed`.
    #[serde(default)]
    pub input: Option<String>,
    /// The topic its camera_info comes from, with `input` (default: `camera_info` beside
    /// `input`, e.g. `/front/zed_node/depth/camera_info`, as the ZED ROS 2 wrapper names it).
    #[serde(default)]
    pub info_input: Option<String>,
    /// Read the camera through the ZED SDK instead of a topic (builds with `zed-sdk` only).
    #[serde(default)]
    pub zed: Option<ZedSdkCamera>,
    /// Where they go (e.g. `/rpl/depth/front`); the camera_info goes to
    /// `<output>/camera_info`.
    pub output: String,
}

impl DriverCamera {
    /// The topic camera_info is read from (none when the SDK gives it).
    pub fn info_topic(&self) -> Option<String> {
        let input = self.input.as_ref()?;
        Some(self.info_input.clone().unwrap_or_else(|| match input.rsplit_once('/') {
            Some((dir, _)) => format!("{dir}/camera_info"),
            None => "camera_info".into(),
        }))
    }

    /// The topic camera_info is relayed to.
    pub fn info_output(&self) -> String {
        format!("{}/camera_info", self.output)
    }
}

/// The `driver:` config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverConfig {
    /// Cameras.
    pub cameras: Vec<DriverCamera>,
    /// Frames kept for the rate and latency statistics.
    #[serde(default = "default_window")]
    pub window: usize,
}

fn default_window() -> usize {
    100
}

impl Validate for DriverConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.cameras.is_empty() {
            return Err(KeyError::new("cameras", "at least one camera"));
        }
        for (i, c) in self.cameras.iter().enumerate() {
            let key = format!("cameras[{i}]");
            if self.cameras[..i].iter().any(|o| o.name == c.name || o.output == c.output) {
                return Err(KeyError::new(key, "duplicate name or output"));
            }
            match (&c.input, &c.zed) {
                (Some(_), None) => {}
                (None, Some(z)) => {
                    z.validate().map_err(|e| e.under("zed").under(&key))?;
                    let same =
                        |o: &DriverCamera| o.zed.as_ref().is_some_and(|y| y.device == z.device);
                    if self.cameras[..i].iter().any(same) {
                        return Err(KeyError::new(format!("{key}.zed.device"), "used twice"));
                    }
                }
                _ => return Err(KeyError::new(key, "needs exactly one of `input` and `zed`")),
            }
            if c.info_input.is_some() && c.info_input == c.input {
                return Err(KeyError::new(format!("{key}.info_input"), "is the depth topic"));
            }
            if c.zed.is_some() && c.info_input.is_some() {
                return Err(KeyError::new(
                    format!("{key}.info_input"),
                    "only with `input` (the SDK gives the calibration)",
                ));
            }
        }
        if self.window < 2 {
            return Err(KeyError::new("window", "must be >= 2"));
        }
        Ok(())
    }
}

/// Statistics of one camera.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CameraStats {
    /// Frames forwarded.
    pub frames: u64,
    /// Frames refused (malformed or not newer than the last).
    pub rejected: u64,
    /// Frame rate over the window, from capture stamps (Hz).
    pub rate_hz: f64,
    /// Median latency over the window: arrival time minus capture stamp (s).
    pub latency_p50: f64,
    /// Largest latency over the window (s).
    pub latency_max: f64,
    /// camera_info messages forwarded.
    pub infos: u64,
    /// camera_info messages refused (unusable, another size than the frames, or older).
    pub infos_rejected: u64,
}

struct Camera {
    last_stamp: Option<f64>,
    /// Width and height of the last forwarded frame.
    size: Option<(u32, u32)>,
    last_info_stamp: Option<f64>,
    stamps: Vec<f64>,
    latencies: Vec<f64>,
    next: usize,
    stats: CameraStats,
    scratch: Vec<f64>,
}

/// The driver core.
pub struct DriverCore {
    cfg: DriverConfig,
    cams: Vec<Camera>,
}

fn secs(h: &rpl_msgs::std_msgs::Header) -> f64 {
    f64::from(h.stamp.sec) + f64::from(h.stamp.nanosec) * 1e-9
}

impl DriverCore {
    /// A core for `cfg` (buffers sized once).
    pub fn new(cfg: DriverConfig) -> DriverCore {
        let w = cfg.window;
        let cams = cfg
            .cameras
            .iter()
            .map(|_| Camera {
                last_stamp: None,
                size: None,
                last_info_stamp: None,
                stamps: Vec::with_capacity(w),
                latencies: Vec::with_capacity(w),
                next: 0,
                stats: CameraStats::default(),
                scratch: Vec::with_capacity(w),
            })
            .collect();
        DriverCore { cfg, cams }
    }

    /// The config.
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// Camera `i`'s statistics.
    pub fn stats(&self, i: usize) -> CameraStats {
        self.cams[i].stats
    }

    /// A frame of camera `i` arriving at `now` (s, the same clock as the stamps): true when it
    /// is to be forwarded.
    pub fn on_frame(&mut self, i: usize, img: &Image, now: f64) -> bool {
        let Some(c) = self.cams.get_mut(i) else { return false };
        let (w, h) = (img.width as usize, img.height as usize);
        let stamp = secs(&img.header);
        let ok = img.encoding == "32FC1"
            && img.is_bigendian == 0
            && w > 0
            && h > 0
            && img.step as usize == w * 4
            && img.data.len() == w * h * 4
            && stamp.is_finite()
            && c.last_stamp.is_none_or(|l| stamp > l);
        if !ok {
            c.stats.rejected += 1;
            return false;
        }
        c.last_stamp = Some(stamp);
        c.size = Some((img.width, img.height));
        let window = self.cfg.window;
        if c.stamps.len() < window {
            c.stamps.push(stamp);
            c.latencies.push(now - stamp);
        } else {
            c.stamps[c.next] = stamp;
            c.latencies[c.next] = now - stamp;
        }
        c.next = (c.next + 1) % window;
        c.stats.frames += 1;
        let n = c.stamps.len();
        if n >= 2 {
            let (lo, hi) = c
                .stamps
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| (a.min(*s), b.max(*s)));
            c.stats.rate_hz = if hi > lo { (n - 1) as f64 / (hi - lo) } else { 0.0 };
        }
        c.scratch.clear();
        c.scratch.extend_from_slice(&c.latencies);
        c.scratch.sort_by(f64::total_cmp);
        c.stats.latency_p50 = c.scratch[c.scratch.len() / 2];
        c.stats.latency_max = c.scratch[c.scratch.len() - 1];
        true
    }

    /// A camera_info of camera `i`: true when it is to be forwarded.
    pub fn on_info(&mut self, i: usize, info: &CameraInfo) -> bool {
        let Some(c) = self.cams.get_mut(i) else { return false };
        let stamp = secs(&info.header);
        let ok = info.is_usable()
            && c.size.is_none_or(|s| s == (info.width, info.height))
            && c.last_info_stamp.is_none_or(|l| stamp >= l);
        if !ok {
            c.stats.infos_rejected += 1;
            return false;
        }
        c.last_info_stamp = Some(stamp);
        c.stats.infos += 1;
        true
    }
}
