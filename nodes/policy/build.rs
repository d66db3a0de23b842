//! Build script: this crate's tests run the sim in-process, so they get the MuJoCo rpath too.
include!("../../sim/mujoco/mujoco_rpath.rs");
