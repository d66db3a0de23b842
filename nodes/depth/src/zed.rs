//! The ZED SDK backend's settings and its pure parts: the `zed:` config of a driver camera,
//! the SDK's depth buffer turned into the same `sensor_msgs/Image` (32FC1, metres, capture
//! stamp) the ZED ROS 2 wrapper publishes, and the left camera's intrinsics scaled to the
//! retrieved size.
//!
//! What it does not do: call the SDK (that is `zed_sdk`, compiled only with the `zed-sdk`
//! feature, on a machine with the SDK and its C API, `libsl_zed_c`, installed).

use rpl_msgs::{builtin_interfaces::Time, sensor_msgs::Image, std_msgs::Header};
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

/// Sensor resolution the SDK opens the camera at (depth is then retrieved resized).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ZedResolution {
    /// 2208 x 1242.
    Hd2k,
    /// 1920 x 1080.
    Hd1080,
    /// 1280 x 720.
    Hd720,
    /// 672 x 376 (the cheapest; the policy uses 240 x 135).
    #[default]
    Vga,
}

impl ZedResolution {
    /// The shim's code (`nodes/depth/zed/rpl_zed.c`).
    pub fn code(self) -> i32 {
        self as i32
    }
}

/// The SDK's depth mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ZedDepthMode {
    /// Fastest.
    #[default]
    Performance,
    /// Denser.
    Quality,
    /// Densest of the stereo modes.
    Ultra,
    /// Learned.
    Neural,
}

impl ZedDepthMode {
    /// The shim's code (`nodes/depth/zed/rpl_zed.c`).
    pub fn code(self) -> i32 {
        self as i32
    }
}

/// A driver camera read through the ZED SDK (`driver.cameras[i].zed`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZedSdkCamera {
    /// The SDK's camera id (0..4, as many as its C API holds; the device index when `serial`
    /// is 0), one per camera.
    pub device: u32,
    /// Serial number of the camera to open (0: by `device`).
    #[serde(default)]
    pub serial: u32,
    /// Sensor resolution.
    #[serde(default)]
    pub resolution: ZedResolution,
    /// Frames per second.
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// Depth mode.
    #[serde(default)]
    pub depth_mode: ZedDepthMode,
    /// Nearest depth the SDK reports (m); nearer reads -inf.
    #[serde(default = "default_min")]
    pub min_depth: f32,
    /// Farthest depth the SDK reports (m); farther reads +inf.
    #[serde(default = "default_max")]
    pub max_depth: f32,
    /// Retrieved image size (the SDK resizes): `[width, height]`.
    #[serde(default = "default_size")]
    pub size: [u32; 2],
    /// `header.frame_id` of the frames (default `<camera>_left_camera_optical_frame`).
    #[serde(default)]
    pub frame_id: Option<String>,
}

fn default_fps() -> u32 {
    15
}
fn default_min() -> f32 {
    0.3
}
fn default_max() -> f32 {
    10.0
}
fn default_size() -> [u32; 2] {
    [240, 135]
}

impl Validate for ZedSdkCamera {
    fn validate(&self) -> Result<(), KeyError> {
        if self.device >= 4 {
            return Err(KeyError::new("device", "must be < 4 (the SDK's C API holds 4 cameras)"));
        }
        if !(1..=120).contains(&self.fps) {
            return Err(KeyError::new("fps", "must be in 1..=120"));
        }
        if !(self.min_depth > 0.0 && self.min_depth.is_finite()) {
            return Err(KeyError::new("min_depth", "must be > 0 m"));
        }
        if !(self.max_depth > self.min_depth && self.max_depth.is_finite()) {
            return Err(KeyError::new("max_depth", "must be finite and > min_depth"));
        }
        if self.size.iter().any(|&s| s == 0 || s > 4416) {
            return Err(KeyError::new("size", "width and height must be in 1..=4416"));
        }
        Ok(())
    }
}

/// The depth frame `depth` (row-major `width x height` metres, the SDK's NaN / -inf / +inf
/// kept) captured at `stamp_ns` (ns since the epoch) as the ZED ROS 2 wrapper publishes it.
pub fn depth_image(depth: &[f32], width: u32, height: u32, stamp_ns: u64, frame_id: &str) -> Image {
    debug_assert_eq!(depth.len(), (width * height) as usize);
    Image {
        header: Header::new(
            Time::from_nanos(i64::try_from(stamp_ns).unwrap_or(i64::MAX)),
            frame_id,
        ),
        height,
        width,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: width * 4,
        data: depth.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length, x.
    pub fx: f64,
    /// Focal length, y.
    pub fy: f64,
    /// Principal point, x.
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
}

/// `k` of a `native` (`[width, height]`) image for the same image resized to `size`: pixel
/// edges map to pixel edges, so a centre `c` becomes `(c + 0.5) s - 0.5`.
pub fn scale_intrinsics(k: Intrinsics, native: [u32; 2], size: [u32; 2]) -> Intrinsics {
    let sx = f64::from(size[0]) / f64::from(native[0]);
    let sy = f64::from(size[1]) / f64::from(native[1]);
    Intrinsics {
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_reads_back_as_the_wrapper_publishes_it() {
        let depth = [1.5, f32::NAN, f32::NEG_INFINITY, f32::INFINITY, 0.25, 9.0];
        let img =
            depth_image(&depth, 3, 2, 1_700_000_001_250_000_000, "front_left_camera_optical_frame");
        assert_eq!((img.width, img.height, img.step, img.encoding.as_str()), (3, 2, 12, "32FC1"));
        assert_eq!((img.header.stamp.sec, img.header.stamp.nanosec), (1_700_000_001, 250_000_000));
        let back: Vec<f32> = img
            .data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(back[0], 1.5);
        assert!(back[1].is_nan() && back[2] == f32::NEG_INFINITY && back[3] == f32::INFINITY);
        assert_eq!(&back[4..], &[0.25, 9.0]);
    }

    #[test]
    fn intrinsics_follow_the_resize() {
        // VGA 672 x 376 down to 240 x 135: the image centre stays the centre.
        let k = Intrinsics { fx: 260.0, fy: 260.0, cx: 335.5, cy: 187.5 };
        let s = scale_intrinsics(k, [672, 376], [240, 135]);
        assert!((s.fx - 260.0 * 240.0 / 672.0).abs() < 1e-12);
        assert!((s.cx - 119.5).abs() < 1e-12 && (s.cy - 67.0).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn bad_settings_name_their_key() {
        let ok: ZedSdkCamera = serde_yaml_ng::from_str("device: 0").expect("defaults");
        assert_eq!((ok.fps, ok.size, ok.resolution), (15, [240, 135], ZedResolution::Vga));
        assert!(ok.validate().is_ok());
        for (yaml, key) in [
            ("device: 4", "device"),
            ("{device: 0, fps: 0}", "fps"),
            ("{device: 0, min_depth: 0}", "min_depth"),
            ("{device: 0, max_depth: 0.2}", "max_depth"),
            ("{device: 0, size: [0, 135]}", "size"),
        ] {
            let c: ZedSdkCamera = serde_yaml_ng::from_str(yaml).expect(yaml);
            assert_eq!(c.validate().expect_err(yaml).key, key, "{yaml}");
        }
        assert!(serde_yaml_ng::from_str::<ZedSdkCamera>("{device: 0, fsp: 15}").is_err());
    }
}
