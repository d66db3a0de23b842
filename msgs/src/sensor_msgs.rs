//! `sensor_msgs`: [`Image`], [`CameraInfo`], [`Imu`], [`JointState`].

use serde::{Deserialize, Serialize};

use crate::{
    geometry_msgs::{Quaternion, Vector3},
    ros_message,
    serde_helpers::byte_vec,
    std_msgs::Header,
};

/// An uncompressed image. Depth from the ZED wrapper is `32FC1` in metres.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Image {
    /// Capture stamp and camera optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding, e.g. `32FC1`, `mono8`, `rgb8`.
    pub encoding: String,
    /// 1 if the pixel data is big endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step * height` bytes.
    #[serde(with = "byte_vec")]
    pub data: Vec<u8>,
}
ros_message!(Image, "defs", "sensor_msgs", "Image", [Header]);

/// A region of interest inside an image.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost column.
    pub x_offset: u32,
    /// Topmost row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether the ROI is of the rectified image.
    pub do_rectify: bool,
}
ros_message!(RegionOfInterest, "defs", "sensor_msgs", "RegionOfInterest", []);

/// Calibration of a camera: intrinsics `k`, rectification `r`, projection `p`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and camera optical frame.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// e.g. `plumb_bob`.
    pub distortion_model: String,
    /// Distortion parameters.
    pub d: Vec<f64>,
    /// Row-major 3x3 intrinsics (fx 0 cx; 0 fy cy; 0 0 1).
    pub k: [f64; 9],
    /// Row-major 3x3 rectification rotation.
    pub r: [f64; 9],
    /// Row-major 3x4 projection.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}
ros_message!(CameraInfo, "defs", "sensor_msgs", "CameraInfo", [Header, RegionOfInterest]);

impl CameraInfo {
    /// A rectified, distortion-free pinhole camera of `width x height` pixels (focal lengths and
    /// principal point in pixels, pixel centres at integer coordinates), as the ZED ROS 2
    /// wrapper publishes for a ZED 2i's depth image (`rational_polynomial`, eight zeros).
    pub fn pinhole(header: Header, width: u32, height: u32, k: [f64; 4]) -> CameraInfo {
        let [fx, fy, cx, cy] = k;
        CameraInfo {
            header,
            height,
            width,
            distortion_model: "rational_polynomial".into(),
            d: vec![0.0; 8],
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..CameraInfo::default()
        }
    }

    /// Whether it describes a usable camera: a non-empty image, finite calibration, positive
    /// focal lengths and `k`'s last row `0 0 1` (whatever the distortion model and its number
    /// of coefficients, none included).
    pub fn is_usable(&self) -> bool {
        let k = &self.k;
        self.width > 0
            && self.height > 0
            && k.iter().chain(&self.r).chain(&self.p).chain(&self.d).all(|v| v.is_finite())
            && k[0] > 0.0
            && k[4] > 0.0
            && k[6] == 0.0
            && k[7] == 0.0
            && k[8] == 1.0
    }
}

/// An IMU reading. A covariance whose first element is -1 means "not provided".
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Imu {
    /// Stamp and IMU frame.
    pub header: Header,
    /// Orientation.
    pub orientation: Quaternion,
    /// Row-major 3x3.
    pub orientation_covariance: [f64; 9],
    /// (rad/s), IMU frame.
    pub angular_velocity: Vector3,
    /// Row-major 3x3.
    pub angular_velocity_covariance: [f64; 9],
    /// (m/s^2), IMU frame.
    pub linear_acceleration: Vector3,
    /// Row-major 3x3.
    pub linear_acceleration_covariance: [f64; 9],
}
ros_message!(Imu, "defs", "sensor_msgs", "Imu", [Header, Quaternion, Vector3]);

/// Named joint positions (rad), velocities (rad/s) and efforts (N m); arrays may be empty.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions.
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}
ros_message!(JointState, "defs", "sensor_msgs", "JointState", [Header]);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pinhole_camera_is_usable_and_a_broken_one_is_not() {
        let info = CameraInfo::pinhole(Header::default(), 240, 135, [96.0, 97.0, 119.5, 67.0]);
        assert!(info.is_usable());
        assert_eq!((info.k[0], info.k[2], info.k[4], info.k[5]), (96.0, 119.5, 97.0, 67.0));
        assert_eq!(
            (info.p[0], info.p[2], info.p[5], info.p[6], info.p[10]),
            (96.0, 119.5, 97.0, 67.0, 1.0)
        );
        let broken: [fn(&mut CameraInfo); 5] = [
            |i| i.width = 0,
            |i| i.k[0] = 0.0,
            |i| i.k[5] = f64::NAN,
            |i| i.k[8] = 0.0,
            |i| i.d[1] = f64::INFINITY,
        ];
        for (n, spoil) in broken.iter().enumerate() {
            let mut bad = info.clone();
            spoil(&mut bad);
            assert!(!bad.is_usable(), "case {n}");
        }
        assert!(!CameraInfo::default().is_usable());
        // Other shapes publishers use: the original ZED's plumb_bob with five, or no `d` at all.
        let mut plumb = info.clone();
        (plumb.distortion_model, plumb.d) = ("plumb_bob".into(), vec![0.0; 5]);
        let mut bare = info.clone();
        (bare.distortion_model, bare.d) = (String::new(), vec![]);
        assert!(plumb.is_usable() && bare.is_usable());
        assert_eq!((info.distortion_model.as_str(), info.d.len()), ("rational_polynomial", 8));
    }
}
