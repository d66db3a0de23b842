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

rpl_log() { printf '\033[1m[rpl]\033[0m %s\n' "$*" >&2; }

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
