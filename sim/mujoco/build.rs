//! Build script: the MuJoCo rpath (shared with crates whose binaries or tests run the sim).
include!("mujoco_rpath.rs");
