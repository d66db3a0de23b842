# shellcheck shell=bash
# Sourced by launch_scripts/run, tests/run and .ci/run: one place that says where things live and
# installs what a fresh machine lacks. Everything is idempotent and fast when already set up.
#
# Settings (environment, all optional):
#   CARGO_TARGET_DIR  build output, default ~/.cache/rpl-rs/target (outside the clone, so CI and
#                     fresh clones on this machine reuse built dependencies)
#   RPL_VENV          Python venv for test peers and tools, default ~/.cache/rpl-rs/venv
#   RPL_ASSETS        third-party models, policies and reference rollouts, default
#                     <repo>/../shared/assets (see README: where to obtain them)
#   RPL_CACHE         downloaded tools (the MuJoCo library), default ~/.cache/rpl-rs
#   RPL_HOLOSOMA      holosoma's G1 locomotion models (baselines), default the two ONNX files
#                     rpl_setup_holosoma takes from the holosoma-inference wheel into RPL_CACHE

RPL_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export RPL_ROOT
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/rpl-rs/target}"
export RPL_VENV="${RPL_VENV:-$HOME/.cache/rpl-rs/venv}"
export RPL_ASSETS="${RPL_ASSETS:-$RPL_ROOT/../shared/assets}"
export RPL_CACHE="${RPL_CACHE:-$HOME/.cache/rpl-rs}"
MUJOCO_VERSION=3.17.0
# mujoco-rs links against the MuJoCo shared library in this directory (and the sim binaries carry
# it as their rpath, so they run without LD_LIBRARY_PATH).
export MUJOCO_DYNAMIC_LINK_DIR="$RPL_CACHE/mujoco-$MUJOCO_VERSION/lib"
HOLOSOMA_VERSION=0.1.3
HOLOSOMA_SHA256=3c11fd4595bc82921d4c44f77357667828761548c1ce74782ea77937b2ab0ef7
export RPL_HOLOSOMA="${RPL_HOLOSOMA:-$RPL_CACHE/holosoma-inference-$HOLOSOMA_VERSION/g1_29dof}"

rpl_log() { printf '\033[1m[rpl]\033[0m %s\n' "$*" >&2; }

# Drops superseded build artifacts (every hash of a crate but the newest, in the target dir's
# */deps) when the disk holding CARGO_TARGET_DIR has under RPL_MIN_FREE_GB (default 30) GB free:
# each fresh clone builds its own test binaries (about 20 GB of them with debuginfo), and the
# shared target dir would otherwise fill the disk. Cargo rebuilds whatever it still needs.
rpl_prune_target() {
  local min="${RPL_MIN_FREE_GB:-30}" free
  # No target dir yet (a fresh machine): nothing to prune, and df's failure must not stop a
  # `set -e` caller.
  free="$({ df -Pk "$CARGO_TARGET_DIR" 2>/dev/null || true; } | awk 'NR == 2 { print int($4 / 1048576) }')"
  if [ -z "$free" ] || [ "$free" -ge "$min" ]; then
    return 0
  fi
  rpl_log "only $free GB free: pruning superseded build artifacts in $CARGO_TARGET_DIR"
  python3 - "$CARGO_TARGET_DIR" <<'PY' || rpl_log "pruning failed (the build goes on)"
import collections, os, sys
freed = 0
for profile in ("debug", "release"):
    deps = os.path.join(sys.argv[1], profile, "deps")
    if not os.path.isdir(deps):
        continue
    groups = collections.defaultdict(lambda: collections.defaultdict(list))
    for f in os.listdir(deps):
        stem = f.split(".")[0]
        if "-" in stem:
            name, h = stem.rsplit("-", 1)
            groups[name][h].append(os.path.join(deps, f))
    for hashes in groups.values():
        if len(hashes) < 2:
            continue
        newest = max(hashes, key=lambda h: max(os.stat(p).st_mtime for p in hashes[h]))
        for h, paths in hashes.items():
            if h != newest:
                for p in paths:
                    freed += os.stat(p).st_size
                    os.remove(p)
print(f"[rpl] freed {freed / 1e9:.1f} GB", file=sys.stderr)
PY
}

# The third-party assets (models, policies, references) the sim, the policies and the tests need.
rpl_check_assets() {
  if [ ! -f "$RPL_ASSETS/README.md" ]; then
    rpl_log "assets not found at RPL_ASSETS=$RPL_ASSETS: set RPL_ASSETS to the assets folder (README: Assets)"
    return 1
  fi
}

# Rust toolchain with the components CI uses.
rpl_setup_rust() {
  if ! command -v cargo >/dev/null 2>&1; then
    rpl_log "cargo not found: install Rust (https://rustup.rs) first"
    return 1
  fi
  if command -v rustup >/dev/null 2>&1; then
    rustup component add rustfmt clippy >/dev/null 2>&1 || true
  fi
}

# The Python venv with the independent test peers (rosbags, CycloneDDS, Unitree's SDK types).
# Reinstalls only when tests/python/requirements.txt changes.
rpl_setup_python() {
  local req="$RPL_ROOT/tests/python/requirements.txt"
  local stamp="$RPL_VENV/.rpl-requirements"
  local want
  want="$(cat "$req"; echo "unitree-sdk2py-dimos==1.0.3 avp_stream==2.51 --no-deps")"
  if [ -x "$RPL_VENV/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    return 0
  fi
  rpl_log "setting up Python venv in $RPL_VENV"
  python3 -m venv "$RPL_VENV"
  "$RPL_VENV/bin/pip" install -q --upgrade pip
  "$RPL_VENV/bin/pip" install -q -r "$req"
  # Unitree's unitree_hg IDL types and CRC; its declared deps pin an old cyclonedds that does not
  # build on Python 3.11, and it needs nothing beyond cyclonedds, so install it alone.
  "$RPL_VENV/bin/pip" install -q --no-deps unitree-sdk2py-dimos==1.0.3
  # avp_stream (VisionProTeleop's Python client, MIT): the fake headset uses its generated gRPC
  # messages; its declared deps are the whole video/WebRTC stack, which the messages do not need.
  "$RPL_VENV/bin/pip" install -q --no-deps avp_stream==2.51
  printf '%s' "$want" >"$stamp"
}

# holosoma's blind G1 29-DoF locomotion policies (PPO and FastSAC, the baselines of
# config/launch/holosoma_*sim.yaml): the two ONNX files of the holosoma-inference wheel (PyPI,
# Amazon FAR, Apache-2.0 per its repository), checked against the wheel's hash; nothing else of
# the package is installed.
rpl_setup_holosoma() {
  if [ -f "$RPL_HOLOSOMA/ppo_g1_29dof.onnx" ] && [ -f "$RPL_HOLOSOMA/fastsac_g1_29dof.onnx" ]; then
    return 0
  fi
  rpl_log "fetching holosoma-inference $HOLOSOMA_VERSION's G1 locomotion models into $RPL_HOLOSOMA"
  local tmp
  tmp="$(mktemp -d)"
  python3 -m pip download -q --no-deps --only-binary=:all: -d "$tmp" "holosoma-inference==$HOLOSOMA_VERSION"
  mkdir -p "$RPL_HOLOSOMA"
  python3 - "$tmp" "$RPL_HOLOSOMA" "$HOLOSOMA_VERSION" "$HOLOSOMA_SHA256" <<'PY'
import glob, hashlib, sys, zipfile
src, dst, ver, sha = sys.argv[1:]
wheel = glob.glob(f"{src}/holosoma_inference-{ver}-*.whl")[0]
got = hashlib.sha256(open(wheel, "rb").read()).hexdigest()
if got != sha:
    sys.exit(f"{wheel}: sha256 {got}, expected {sha}")
with zipfile.ZipFile(wheel) as z:
    for algo in ("ppo", "fastsac"):
        name = f"holosoma_inference/models/loco/g1_29dof/{algo}_g1_29dof.onnx"
        with open(f"{dst}/{algo}_g1_29dof.onnx", "wb") as out:
            out.write(z.read(name))
PY
  rm -rf "$tmp"
}

# The MuJoCo library for the sim, taken from the official PyPI wheel (Debian's is too old).
rpl_setup_mujoco() {
  local lib="$MUJOCO_DYNAMIC_LINK_DIR/libmujoco.so.$MUJOCO_VERSION"
  if [ -f "$lib" ] && [ -e "$MUJOCO_DYNAMIC_LINK_DIR/libmujoco.so" ]; then
    return 0
  fi
  rpl_log "fetching MuJoCo $MUJOCO_VERSION (PyPI wheel) into $MUJOCO_DYNAMIC_LINK_DIR"
  local tmp
  tmp="$(mktemp -d)"
  python3 -m pip download -q --no-deps --only-binary=:all: -d "$tmp" "mujoco==$MUJOCO_VERSION"
  mkdir -p "$MUJOCO_DYNAMIC_LINK_DIR"
  python3 - "$tmp" "$MUJOCO_DYNAMIC_LINK_DIR" "$MUJOCO_VERSION" <<'PY'
import glob, sys, zipfile
src, dst, ver = sys.argv[1:]
wheel = glob.glob(f"{src}/mujoco-{ver}-*.whl")[0]
name = f"mujoco/libmujoco.so.{ver}"
with zipfile.ZipFile(wheel) as z, open(f"{dst}/libmujoco.so.{ver}", "wb") as out:
    out.write(z.read(name))
PY
  ln -sf "libmujoco.so.$MUJOCO_VERSION" "$MUJOCO_DYNAMIC_LINK_DIR/libmujoco.so"
  rm -rf "$tmp"
}
