// Lets binaries and tests that link the sim find the MuJoCo library at run time without
// LD_LIBRARY_PATH: the directory mujoco-rs linked against (`MUJOCO_DYNAMIC_LINK_DIR`, set by
// launch_scripts/setup.sh) becomes their rpath.

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
