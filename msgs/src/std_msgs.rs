//! `std_msgs`: [`Header`] and [`String`].

use serde::{Deserialize, Serialize};

use crate::{builtin_interfaces::Time, ros_message};

/// Stamp and coordinate frame of stamped data.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When the data was acquired or computed.
    pub stamp: Time,
    /// Coordinate frame the data is expressed in.
    pub frame_id: std::string::String,
}
ros_message!(Header, "defs", "std_msgs", "Header", [Time]);

/// A single string.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct String {
    /// The text.
    pub data: std::string::String,
}
ros_message!(String, "defs", "std_msgs", "String", []);

impl Header {
    /// A header with `stamp` and `frame_id`.
    pub fn new(stamp: Time, frame_id: impl Into<std::string::String>) -> Header {
        Header { stamp, frame_id: frame_id.into() }
    }
}
