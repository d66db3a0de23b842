//! Generates the Apple Vision Pro gRPC client from `proto/handtracking.proto` with a vendored
//! `protoc`, so a build needs no system protobuf compiler.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/handtracking.proto");
    let mut config = prost_build::Config::new();
    config.protoc_executable(protoc_bin_vendored::protoc_bin_path()?);
    tonic_prost_build::configure().build_server(false).compile_with_config(
        config,
        &["proto/handtracking.proto"],
        &["proto"],
    )?;
    Ok(())
}
