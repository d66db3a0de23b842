//! Build script: the evaluator links the sim, so its binary and tests get the MuJoCo rpath.
include!("../sim/mujoco/mujoco_rpath.rs");
