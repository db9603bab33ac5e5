#!/usr/bin/env bash
# Provision what cassette needs, idempotently: MuJoCo 3.17.0 (from the PyPI wheel), libhdf5 (Debian),
# and a Python venv with the interop peers. Everything lands in .deps/ (git-ignored).
set -euo pipefail
cd "$(dirname "$0")/.."
DEPS="$PWD/.deps"
MJ_VERSION=3.17.0
MJ_LIB="$DEPS/mujoco/lib"
mkdir -p "$DEPS"

say() { echo "deps: $*" >&2; }

# 1. MuJoCo shared library, taken out of the official Python wheel.
if [ ! -f "$MJ_LIB/libmujoco.so.$MJ_VERSION" ]; then
  say "fetching mujoco==$MJ_VERSION wheel from PyPI"
  tmp=$(mktemp -d)
  python3 -m pip download --quiet --no-deps --only-binary=:all: "mujoco==$MJ_VERSION" -d "$tmp"
  mkdir -p "$MJ_LIB"
  python3 - "$tmp"/mujoco-*.whl "$MJ_LIB" "$MJ_VERSION" <<'PY'
import sys, zipfile, shutil, os
whl, out, ver = sys.argv[1], sys.argv[2], sys.argv[3]
name = f"mujoco/libmujoco.so.{ver}"
with zipfile.ZipFile(whl) as z, z.open(name) as src, open(os.path.join(out, f"libmujoco.so.{ver}.tmp"), "wb") as dst:
    shutil.copyfileobj(src, dst)
os.rename(os.path.join(out, f"libmujoco.so.{ver}.tmp"), os.path.join(out, f"libmujoco.so.{ver}"))
PY
  ln -sf "libmujoco.so.$MJ_VERSION" "$MJ_LIB/libmujoco.so"
  cp "$tmp"/mujoco-*.whl "$DEPS/" 2>/dev/null || true
  rm -rf "$tmp"
fi

# The toolchain's formatter and linter, which `make test` runs (rustup's default profile has both).
for tool in fmt clippy; do
  if ! cargo "$tool" --version >/dev/null 2>&1; then
    if command -v rustup >/dev/null; then
      say "adding the rust toolchain's $tool"
      rustup component add "$( [ "$tool" = fmt ] && echo rustfmt || echo clippy )"
    else
      say "cargo $tool is missing: install the toolchain's rustfmt and clippy components"; exit 1
    fi
  fi
done

# 2. libhdf5 + pkg-config from Debian (for the HDF5 interop).
if ! (command -v pkg-config >/dev/null && pkg-config --exists hdf5 2>/dev/null); then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    say "installing libhdf5-dev from Debian"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libhdf5-dev pkg-config >/dev/null
  else
    say "libhdf5 not found: install libhdf5-dev and pkg-config (Debian) and re-run"; exit 1
  fi
fi

# 2b. A TrueType font for the learning-curve plots (Debian's DejaVu Sans).
if [ ! -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] && [ -z "${CASSETTE_FONT:-}" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    say "installing fonts-dejavu-core from Debian (plot labels)"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq fonts-dejavu-core >/dev/null
  else
    say "no DejaVu font: learning-curve plots will be skipped; install fonts-dejavu-core or set CASSETTE_FONT=/path/font.ttf"
  fi
fi

# 3. Python peers for interop tests (pyarrow, polars, DuckDB, h5py, minari, mcap readers, mujoco for the
#    reference loop, gymnasium for the Gym-MuJoCo fidelity tests, ray for the two-node cluster test of
#    python/cassette_ray). Bump the stamp when the list changes, so existing venvs get the new peers.
VENV="$DEPS/venv"
STAMP="$VENV/.cassette-peers-v6"
if [ ! -f "$STAMP" ]; then
  say "creating the Python venv for interop tests"
  [ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --upgrade pip
  "$VENV/bin/pip" install --quiet numpy pyarrow polars duckdb "mujoco==$MJ_VERSION" "gymnasium[mujoco]==1.4.0" \
    h5py minari pillow mcap mcap-ros2-support mcap-ros1-support mcap-protobuf-support "mcap-ros2idl-support==0.2.0" protobuf rosbags "ray[data]==2.60.0"
  touch "$STAMP"
fi
# 4. Node with the pinned @mcap/core that writes the MCAP conformance inputs
#    (tests/conformance/generate.mjs). The stamp is the lock file: a new pin reinstalls.
NODE_DIR="$DEPS/node"
LOCK=tests/conformance/package-lock.json
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    say "installing nodejs and npm from Debian (MCAP conformance inputs)"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm >/dev/null
  else
    say "node not found: install nodejs and npm (Debian) and re-run"; exit 1
  fi
fi
if ! cmp -s "$LOCK" "$NODE_DIR/.installed-lock.json"; then
  say "installing the pinned @mcap/core into $NODE_DIR"
  rm -rf "$NODE_DIR" && mkdir -p "$NODE_DIR"
  cp tests/conformance/package.json "$LOCK" "$NODE_DIR/"
  (cd "$NODE_DIR" && npm ci --silent --no-audit --no-fund) || { rm -rf "$NODE_DIR"; exit 1; }
  cp "$LOCK" "$NODE_DIR/.installed-lock.json"
fi
say "ok ($MJ_LIB, $(pkg-config --modversion hdf5 2>/dev/null || echo hdf5), $VENV, node $(node --version))"
