//! `rpl-msgs`: the message types of the rpl-rs stack, as plain data.
//!
//! What it does:
//! - Rust types for every message the stack sends or receives: the standard ROS 2 types it uses
//!   ([`builtin_interfaces`], [`std_msgs`], [`geometry_msgs`], [`sensor_msgs`],
//!   [`rosgraph_msgs`], [`nav_msgs`]), the Unitree G1 low-level API ([`unitree_hg`], with
//!   Unitree's CRC) and the project's own package ([`rpl_msgs`]).
//! - Each struct lists its fields in `.msg` order with serde derives, so any serde CDR encoder
//!   (ros2-client / RustDDS use `cdr-encoding`) writes the same bytes as ROS 2 and as Unitree's
//!   CycloneDDS IDL types. Fixed-size arrays serialize without a length, sequences with one.
//! - Each type implements [`RosMessage`]: its ROS 2 package and name, DDS type name and the
//!   `.msg` definition text (the files under `msgs/defs` and `msgs/ros2`, which are also ROS 2
//!   packages that colcon builds).
//!
//! What it does not do: no I/O, no DDS, no allocation beyond what a field's `Vec`/`String` holds.
//! Transport lives in `rpl-runtime`.
//!
//! Quick start:
//! ```
//! use rpl_msgs::{RosMessage, unitree_hg::LowCmd};
//! let mut cmd = LowCmd::default();
//! cmd.motor_cmd[0].mode = 1;
//! cmd.stamp_crc();
//! assert!(cmd.crc_ok());
//! assert_eq!(LowCmd::TYPE.dds_name, "unitree_hg::msg::dds_::LowCmd_");
//! ```

pub mod builtin_interfaces;
pub mod convert;
pub mod geometry_msgs;
pub mod nav_msgs;
pub mod rosgraph_msgs;
pub mod rpl_msgs;
pub mod sensor_msgs;
mod serde_helpers;
pub mod std_msgs;
pub mod unitree_hg;

use serde::{Serialize, de::DeserializeOwned};

/// What a ROS 2 message type is called and how it is defined.
#[derive(Debug)]
pub struct TypeDescription {
    /// ROS 2 package, e.g. `sensor_msgs`.
    pub package: &'static str,
    /// Type name inside the package, e.g. `Image`.
    pub name: &'static str,
    /// `package/msg/Name`, the ROS 2 name.
    pub full_name: &'static str,
    /// The DDS type name ROS 2 (and Unitree) put on the wire, e.g. `sensor_msgs::msg::dds_::Image_`.
    pub dds_name: &'static str,
    /// The `.msg` definition text.
    pub definition: &'static str,
    /// The message types this one's fields use directly.
    pub dependencies: &'static [&'static TypeDescription],
}

impl TypeDescription {
    /// This type and every type it depends on (transitively), each once, depth first, this type
    /// first: the order `ros2 bag` writes definitions into a schema.
    pub fn with_dependencies(&'static self) -> Vec<&'static TypeDescription> {
        fn walk(t: &'static TypeDescription, out: &mut Vec<&'static TypeDescription>) {
            if out.iter().any(|o| o.full_name == t.full_name) {
                return;
            }
            out.push(t);
            for d in t.dependencies {
                walk(d, out);
            }
        }
        let mut out = Vec::new();
        walk(self, &mut out);
        out
    }

    /// The schema text `ros2 bag record` stores for this type (MCAP encoding `ros2msg`): its
    /// definition, then each dependency under a line of 80 `=` and `MSG: pkg/msg/Type`.
    pub fn ros2msg_schema(&'static self) -> String {
        let mut out = String::new();
        for (i, d) in self.with_dependencies().into_iter().enumerate() {
            if i > 0 {
                out.push_str(&"=".repeat(80));
                out.push('\n');
                out.push_str(&format!("MSG: {}/{}\n", d.package, d.name));
            }
            out.push_str(d.definition);
            if !d.definition.ends_with('\n') {
                out.push('\n');
            }
        }
        out
    }
}

/// A ROS 2 message type: serde (de)serializable data with a name and a definition.
pub trait RosMessage:
    Serialize + DeserializeOwned + Clone + PartialEq + std::fmt::Debug + Default + Send + 'static
{
    /// Name and definition of this type.
    const TYPE: &'static TypeDescription;

    /// For types that carry a checksum (Unitree's `LowCmd`, `LowState`): whether it matches.
    /// `None` for types without one.
    fn checksum_ok(&self) -> Option<bool> {
        None
    }

    /// For types that carry a checksum: recompute and store it. No-op otherwise.
    fn stamp_checksum(&mut self) {}
}

/// Calls back with a message type chosen at run time by name (see [`visit_type`]).
pub trait MessageVisitor {
    /// What the visit returns.
    type Output;
    /// Called with the type whose name matched.
    fn visit<M: RosMessage>(self) -> Self::Output;
}

macro_rules! all_types {
    ($m:ident) => {
        $m! {
            builtin_interfaces::Time,
            builtin_interfaces::Duration,
            std_msgs::Header,
            std_msgs::String,
            geometry_msgs::Vector3,
            geometry_msgs::Point,
            geometry_msgs::Quaternion,
            geometry_msgs::Pose,
            geometry_msgs::PoseStamped,
            geometry_msgs::PoseWithCovariance,
            geometry_msgs::Twist,
            geometry_msgs::TwistStamped,
            geometry_msgs::TwistWithCovariance,
            geometry_msgs::Transform,
            geometry_msgs::TransformStamped,
            sensor_msgs::Image,
            sensor_msgs::RegionOfInterest,
            sensor_msgs::CameraInfo,
            sensor_msgs::Imu,
            sensor_msgs::JointState,
            rosgraph_msgs::Clock,
            nav_msgs::Odometry,
            unitree_hg::MotorCmd,
            unitree_hg::LowCmd,
            unitree_hg::IMUState,
            unitree_hg::MotorState,
            unitree_hg::LowState,
            rpl_msgs::LocomotionCommand,
            rpl_msgs::UpperBodyCommand,
            rpl_msgs::JointTargets,
            rpl_msgs::WirelessRemote,
            rpl_msgs::RobotState,
            rpl_msgs::DepthObservation,
            rpl_msgs::BridgeStatus,
            rpl_msgs::BridgeRequest,
            rpl_msgs::NodeHealth,
            rpl_msgs::HeightScan,
            rpl_msgs::TaskStatus,
            rpl_msgs::PolicyOutput
        }
    };
}

macro_rules! type_list {
    ($($t:ty),*) => {
        &[$(<$t as RosMessage>::TYPE),*]
    };
}

/// Every message type this crate defines.
pub const ALL_TYPES: &[&TypeDescription] = all_types!(type_list);

/// Runs `visitor` with the type named `name`: `pkg/msg/Name`, `pkg/Name` or the DDS name
/// `pkg::msg::dds_::Name_`. Returns `None` if no type has that name.
pub fn visit_type<V: MessageVisitor>(name: &str, visitor: V) -> Option<V::Output> {
    macro_rules! dispatch {
        ($($t:ty),*) => {
            $(
                if type_matches(<$t as RosMessage>::TYPE, name) {
                    return Some(visitor.visit::<$t>());
                }
            )*
        };
    }
    all_types!(dispatch);
    None
}

/// Finds a type description by any of the names [`visit_type`] accepts.
pub fn find_type(name: &str) -> Option<&'static TypeDescription> {
    ALL_TYPES.iter().copied().find(|t| type_matches(t, name))
}

fn type_matches(t: &TypeDescription, name: &str) -> bool {
    name == t.full_name
        || name == t.dds_name
        || name.split_once('/').is_some_and(|(p, n)| p == t.package && n == t.name)
}

/// Implements [`RosMessage`] for a type whose `.msg` file is `<dir>/<pkg>/msg/<Name>.msg`.
macro_rules! ros_message {
    ($ty:ty, $dir:literal, $pkg:literal, $name:literal, [$($dep:ty),* $(,)?] $(, $crc:ident)?) => {
        impl $crate::RosMessage for $ty {
            const TYPE: &'static $crate::TypeDescription = &$crate::TypeDescription {
                package: $pkg,
                name: $name,
                full_name: concat!($pkg, "/msg/", $name),
                dds_name: concat!($pkg, "::msg::dds_::", $name, "_"),
                definition: include_str!(concat!(
                    env!("CARGO_MANIFEST_DIR"), "/", $dir, "/", $pkg, "/msg/", $name, ".msg"
                )),
                dependencies: &[$(<$dep as $crate::RosMessage>::TYPE),*],
            };
            $($crate::ros_message!(@$crc);)?
        }
    };
    (@crc) => {
        fn checksum_ok(&self) -> Option<bool> {
            Some(self.crc_ok())
        }
        fn stamp_checksum(&mut self) {
            self.stamp_crc();
        }
    };
}
pub(crate) use ros_message;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_in_every_form() {
        for t in ALL_TYPES {
            let short = format!("{}/{}", t.package, t.name);
            for name in [t.full_name, t.dds_name, &short] {
                assert_eq!(find_type(name).map(|f| f.full_name), Some(t.full_name), "{name}");
            }
        }
        assert!(find_type("unitree_hg/msg/LowCmdX").is_none());
        assert!(find_type("LowCmd").is_none());
    }

    #[test]
    fn names_are_unique() {
        for (i, a) in ALL_TYPES.iter().enumerate() {
            for b in &ALL_TYPES[i + 1..] {
                assert_ne!(a.full_name, b.full_name);
            }
        }
    }

    #[test]
    fn definitions_name_their_dependencies() {
        // Every dependency is referenced in the definition text, and every non-builtin field type
        // in the text is a declared dependency: the schema a recorder writes is then complete.
        const BUILTIN: &[&str] = &[
            "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
            "uint64", "float32", "float64", "string",
        ];
        for t in ALL_TYPES {
            let mut used = Vec::new();
            for line in t.definition.lines() {
                let line = line.split('#').next().unwrap_or("").trim();
                let Some(ty) = line.split_whitespace().next() else { continue };
                let base = ty.split('[').next().unwrap_or(ty);
                if BUILTIN.contains(&base) {
                    continue;
                }
                let (pkg, name) = base.split_once('/').unwrap_or((t.package, base));
                used.push((pkg.to_string(), name.to_string()));
            }
            for (pkg, name) in &used {
                assert!(
                    t.dependencies.iter().any(|d| d.package == pkg && d.name == name),
                    "{} uses {pkg}/{name} but does not declare it",
                    t.full_name
                );
            }
            for d in t.dependencies {
                assert!(
                    used.iter().any(|(p, n)| p == d.package && n == d.name),
                    "{} declares {} but does not use it",
                    t.full_name,
                    d.full_name
                );
            }
        }
    }

    #[test]
    fn dependency_walk_lists_each_type_once() {
        let all = nav_msgs::Odometry::TYPE.with_dependencies();
        let names: Vec<_> = all.iter().map(|t| t.full_name).collect();
        assert_eq!(
            names,
            [
                "nav_msgs/msg/Odometry",
                "std_msgs/msg/Header",
                "builtin_interfaces/msg/Time",
                "geometry_msgs/msg/PoseWithCovariance",
                "geometry_msgs/msg/Pose",
                "geometry_msgs/msg/Point",
                "geometry_msgs/msg/Quaternion",
                "geometry_msgs/msg/TwistWithCovariance",
                "geometry_msgs/msg/Twist",
                "geometry_msgs/msg/Vector3",
            ]
        );
    }
}
