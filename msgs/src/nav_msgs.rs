//! `nav_msgs`: [`Odometry`] (the sim's ground-truth pelvis pose and velocity).

use serde::{Deserialize, Serialize};

use crate::{
    geometry_msgs::{PoseWithCovariance, TwistWithCovariance},
    ros_message,
    std_msgs::Header,
};

/// Pose in `header.frame_id` and velocity in `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the frame of the pose.
    pub header: Header,
    /// The frame of the twist (the body).
    pub child_frame_id: String,
    /// Body pose.
    pub pose: PoseWithCovariance,
    /// Body velocity.
    pub twist: TwistWithCovariance,
}
ros_message!(
    Odometry,
    "defs",
    "nav_msgs",
    "Odometry",
    [Header, PoseWithCovariance, TwistWithCovariance]
);
