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
