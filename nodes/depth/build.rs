//! With the `zed-sdk` feature: compiles the ZED shim (`zed/rpl_zed.c`) against the installed
//! SDK's C API headers and links `libsl_zed_c`. Without it: nothing.

fn main() {
    println!("cargo::rerun-if-changed=zed/rpl_zed.c");
    println!("cargo::rerun-if-env-changed=ZED_SDK_ROOT");
    println!("cargo::rerun-if-env-changed=CUDA_HOME");
    #[cfg(feature = "zed-sdk")]
    {
        let env = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.to_string());
        let zed = std::path::PathBuf::from(env("ZED_SDK_ROOT", "/usr/local/zed"));
        let cuda = std::path::PathBuf::from(env("CUDA_HOME", "/usr/local/cuda"));
        let header = zed.join("include/sl/c_api/zed_interface.h");
        if !header.exists() {
            panic!(
                "feature zed-sdk: {} not found; install the ZED SDK and its C API \
                 (github.com/stereolabs/zed-c-api) or set ZED_SDK_ROOT",
                header.display()
            );
        }
        cc::Build::new()
            .file("zed/rpl_zed.c")
            .include(zed.join("include"))
            .include(cuda.join("include"))
            .flag_if_supported("-std=c11")
            .compile("rpl_zed");
        println!("cargo::rustc-link-search=native={}", zed.join("lib").display());
        println!("cargo::rustc-link-lib=dylib=sl_zed_c");
    }
}
