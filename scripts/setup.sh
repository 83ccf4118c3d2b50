#!/usr/bin/env bash
# Idempotent setup for a fresh machine: fetches MuJoCo's shared library (from the PyPI wheel
# mujoco==3.17.0, the exact version mujoco-rs 7.0.0 binds) into .deps/mujoco/lib, and, unless
# EMBODIED_NO_VIEWER=1, the rerun viewer (rerun-sdk==0.36.3) into .deps/venv.
# A no-op once done. Called by `make run` and `make test`; safe to call by hand.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deps="$root/.deps"
lib="$deps/mujoco/lib"
MJ_VERSION=3.17.0
RERUN_VERSION=0.36.3

die() { echo "setup: error: $*" >&2; exit 1; }

if [ ! -e "$lib/libmujoco.so.$MJ_VERSION" ] || [ ! -L "$lib/libmujoco.so" ]; then
  command -v python3 >/dev/null || die "python3 (with pip) is needed to download the MuJoCo wheel from PyPI"
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  echo "setup: downloading mujoco==$MJ_VERSION wheel from PyPI (for libmujoco.so only)"
  # Explicit platform and Python version: the machine's own Python does not matter.
  python3 -m pip download --quiet --no-deps --only-binary=:all: \
      --platform manylinux_2_28_x86_64 --python-version 3.12 \
      "mujoco==$MJ_VERSION" -d "$tmp" \
    || die "could not download mujoco==$MJ_VERSION from PyPI (is the registry reachable?)"
  whl="$(ls "$tmp"/mujoco-*.whl 2>/dev/null | head -n1)"
  [ -n "$whl" ] || die "pip returned no mujoco wheel"
  mkdir -p "$lib"
  python3 - "$whl" "$lib" "$MJ_VERSION" <<'PY' || die "could not extract libmujoco.so from the wheel"
import sys, zipfile, shutil, os
whl, lib, ver = sys.argv[1:4]
name = f"mujoco/libmujoco.so.{ver}"
with zipfile.ZipFile(whl) as z:
    with z.open(name) as src, open(os.path.join(lib, f"libmujoco.so.{ver}.tmp"), "wb") as dst:
        shutil.copyfileobj(src, dst)
os.replace(os.path.join(lib, f"libmujoco.so.{ver}.tmp"), os.path.join(lib, f"libmujoco.so.{ver}"))
PY
  ln -sfn "libmujoco.so.$MJ_VERSION" "$lib/libmujoco.so"
  echo "setup: MuJoCo $MJ_VERSION ready in $lib"
fi

# The rerun viewer is optional (recordings are written without it); tests that need it skip
# with a message when it is missing. Headless screenshots also need Mesa's Vulkan driver.
if [ "${EMBODIED_NO_VIEWER:-0}" != "1" ] && [ ! -x "$deps/venv/bin/rerun" ]; then
  echo "setup: installing the rerun viewer (rerun-sdk==$RERUN_VERSION) into .deps/venv"
  if python3 -m venv "$deps/venv" >/dev/null 2>&1 \
     && "$deps/venv/bin/pip" install --quiet "rerun-sdk==$RERUN_VERSION"; then
    "$deps/venv/bin/rerun" analytics disable >/dev/null 2>&1 || true
    echo "setup: viewer ready: $deps/venv/bin/rerun"
  else
    echo "setup: warning: could not install rerun-sdk; viewer tests will be skipped" >&2
    rm -rf "$deps/venv"
  fi
fi
if [ "${EMBODIED_NO_VIEWER:-0}" != "1" ] && [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null \
   && ! dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; then
  echo "setup: installing mesa-vulkan-drivers libvulkan1 (headless viewer screenshots)"
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null) \
    || echo "setup: warning: could not install Mesa's Vulkan driver; screenshot test will be skipped" >&2
fi
exit 0
