//! Where third-party files live. Configs name asset files as `{assets}/robots/...`; `{assets}`
//! is the one documented setting `RPL_ASSETS`, defaulting to `../shared/assets` next to the
//! source tree this binary was built from. Model weights a user downloads (RPL's released
//! student and teachers) are named `{models}/...`: the setting `RPL_MODELS`, defaulting to
//! `models/` in that source tree (git-ignored: weights are never committed); holosoma's
//! locomotion models are `{holosoma}/...` (`RPL_HOLOSOMA`, else `{models}/holosoma`). Also where
//! the benchmarks' Python is.

use std::path::{Path, PathBuf};

/// The environment variable that points at the assets folder.
pub const ASSETS_ENV: &str = "RPL_ASSETS";

/// The environment variable that points at downloaded model weights.
pub const MODELS_ENV: &str = "RPL_MODELS";

/// The environment variable that points at holosoma's G1 locomotion models (the
/// `models/loco/g1_29dof` folder of the holosoma-inference package).
pub const HOLOSOMA_ENV: &str = "RPL_HOLOSOMA";

/// holosoma's models: `$RPL_HOLOSOMA`, else `<models>/holosoma`.
pub fn holosoma_dir() -> PathBuf {
    match std::env::var_os(HOLOSOMA_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => models_dir().join("holosoma"),
    }
}

/// The models folder: `$RPL_MODELS`, else `<workspace>/models`.
pub fn models_dir() -> PathBuf {
    match std::env::var_os(MODELS_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models"),
    }
}

/// The assets folder: `$RPL_ASSETS`, else `<workspace>/../shared/assets`.
pub fn assets_dir() -> PathBuf {
    match std::env::var_os(ASSETS_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/assets"),
    }
}

/// The Python that benchmarks run their reference peers with: `$RPL_VENV/bin/python` (the venv
/// the project's setup makes), else `python3` on PATH.
pub fn venv_python() -> PathBuf {
    match std::env::var_os("RPL_VENV") {
        Some(v) => PathBuf::from(v).join("bin/python"),
        None => PathBuf::from("python3"),
    }
}

/// Expands `{assets}`, `{models}` and `{holosoma}` in a configured path; a relative result is
/// taken relative to `base` (the directory of the config file that named it).
pub fn expand(path: &str, base: Option<&Path>) -> PathBuf {
    let mut expanded = path.to_string();
    if expanded.contains("{holosoma}") {
        expanded = expanded.replace("{holosoma}", &holosoma_dir().to_string_lossy());
    }
    if expanded.contains("{assets}") {
        expanded = expanded.replace("{assets}", &assets_dir().to_string_lossy());
    }
    if expanded.contains("{models}") {
        expanded = expanded.replace("{models}", &models_dir().to_string_lossy());
    }
    let expanded = PathBuf::from(expanded);
    match base {
        Some(b) if expanded.is_relative() => b.join(expanded),
        _ => expanded,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expands_assets_and_relative_paths() {
        let a = expand("{assets}/robots/x.xml", None);
        assert!(a.ends_with("robots/x.xml"));
        assert!(a.starts_with(assets_dir()));
        let m = expand("{models}/student.onnx", None);
        assert!(m.ends_with("student.onnx"));
        assert!(m.starts_with(models_dir()));
        assert_eq!(expand("m.xml", Some(Path::new("/cfg"))), PathBuf::from("/cfg/m.xml"));
        assert_eq!(expand("/abs/m.xml", Some(Path::new("/cfg"))), PathBuf::from("/abs/m.xml"));
    }
}
