//! Helpers shared by this crate's integration tests (`mod common;` in a test file).
//!
//! [`rpl_fixture`] gives the RPL stand-in models made by `nodes/policy/fixtures/make_rpl.py`:
//!
//! ```ignore
//! mod common;
//!
//! #[test]
//! fn my_test() {
//!     let Some(student) = common::rpl_fixture(common::RPL_STUDENT) else { return };
//!     // ... load `student` (a PathBuf) ...
//! }
//! ```
//!
//! The models are about 5 MB each and not committed; they are generated once per build
//! directory (per version of the script) under `CARGO_TARGET_TMPDIR`, with
//! `$RPL_VENV/bin/python` (else `python3`). Several test binaries may ask at once: each
//! generates into a temporary directory and renames it into place, and the first rename wins.

#![allow(dead_code)] // each test binary uses its own part of this module

use std::{
    path::{Path, PathBuf},
    process::Command,
    sync::OnceLock,
};

/// Set to skip (not fail) the tests that need the fixtures when Python, onnx or numpy is missing.
pub const SKIP_ENV: &str = "RPL_SKIP_RPL_FIXTURES";

/// RPL's depth student stand-in: `actor_obs_lower_body` [1, 5761], `actor_obs_upper_body`
/// [1, 575] -> `action` [1, 29], opset 14 (contract sections 1.2, 1.3, 3.3).
pub const RPL_STUDENT: &str = "rpl_student_fixture.onnx";

/// RPL's height-map teacher stand-in: `actor_obs_lower_body` [1, 735], `actor_obs_upper_body`
/// [1, 575] -> `action` [1, 29], opset 17.
pub const RPL_TEACHER: &str = "rpl_teacher_fixture.onnx";

/// The path of RPL fixture `name` ([`RPL_STUDENT`] or [`RPL_TEACHER`]), generated on first use.
///
/// Without a Python with `onnx` and `numpy` it panics naming what is missing, or, with
/// [`SKIP_ENV`] set, returns None after printing `skipped: <why>` (the caller then returns).
/// Panics when the script itself fails or `name` is not one of its outputs: that is a bug, not
/// a missing tool.
pub fn rpl_fixture(name: &str) -> Option<PathBuf> {
    static DIR: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match DIR.get_or_init(generate) {
        Ok(dir) => {
            let path = dir.join(name);
            assert!(path.is_file(), "make_rpl.py made no {name} in {}", dir.display());
            Some(path)
        }
        // A test harness captures what a passing test prints, so a skip would look like a
        // pass: without the tools the tests fail, unless the caller says to skip them.
        Err(why) if std::env::var_os(SKIP_ENV).is_some() => {
            eprintln!("skipped ({SKIP_ENV} is set): {why}");
            None
        }
        Err(why) => panic!(
            "the RPL fixtures need Python with onnx and numpy: {why} (./tests/run sets up \
             $RPL_VENV; set {SKIP_ENV}=1 to skip these tests instead)"
        ),
    }
}

fn script() -> PathBuf {
    // Relative to the workspace, so another crate's tests may include this module too.
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../nodes/policy/fixtures/make_rpl.py")
}

/// FNV-1a of the script, so an edited script makes new fixtures.
fn script_hash(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}

/// Makes (or finds) the directory of fixtures; Err(why) when Python or onnx is missing.
fn generate() -> Result<PathBuf, String> {
    let script = script();
    let bytes = std::fs::read(&script).unwrap_or_else(|e| panic!("{}: {e}", script.display()));
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("rpl-fixtures-{:016x}", script_hash(&bytes)));
    if dir.join(RPL_STUDENT).is_file() && dir.join(RPL_TEACHER).is_file() {
        return Ok(dir);
    }
    let python = rpl_runtime::paths::venv_python();
    let probe = Command::new(&python).args(["-c", "import onnx, numpy"]).output();
    match probe {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            let msg = String::from_utf8_lossy(&o.stderr);
            let last = msg.lines().last().unwrap_or("").to_string();
            return Err(format!("{} cannot import onnx and numpy ({last})", python.display()));
        }
        Err(e) => return Err(format!("no Python at {} ({e})", python.display())),
    }
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let tmp = dir.with_extension(format!("tmp-{}-{nanos}", std::process::id()));
    let out = Command::new(&python)
        .arg(&script)
        .arg(&tmp)
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", script.display()));
    assert!(
        out.status.success(),
        "{} failed:\n{}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    // The first rename wins; a loser finds the directory in place and drops its copy.
    if std::fs::rename(&tmp, &dir).is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
        assert!(dir.join(RPL_STUDENT).is_file(), "no fixtures in {}", dir.display());
    }
    Ok(dir)
}
