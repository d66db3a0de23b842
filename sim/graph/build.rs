//! Build script: the graph links the sim, so its binary and tests get the MuJoCo rpath.
include!("../mujoco/mujoco_rpath.rs");
