#!/usr/bin/env bash
# Sets up everything scdd needs on a Debian machine: compilers (host and Cortex-M4F), CMake,
# and a Python venv in .venv with the pinned packages and scdd itself. Idempotent and quick
# when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
command -v cc >/dev/null 2>&1 || need+=(gcc)
command -v cmake >/dev/null 2>&1 || need+=(cmake)
command -v arm-none-eabi-gcc >/dev/null 2>&1 || need+=(gcc-arm-none-eabi)
[ -e /usr/lib/arm-none-eabi/include/stdlib.h ] || need+=(libnewlib-arm-none-eabi)
command -v python3 >/dev/null 2>&1 || need+=(python3 python3-venv)
command -v qemu-system-arm >/dev/null 2>&1 || need+=(qemu-system-arm)  # the emulated Cortex-M4F (scdd embedded --run)
command -v g++ >/dev/null 2>&1 || need+=(g++)
[ -d /usr/include/eigen3 ] || need+=(libeigen3-dev)  # the Pinocchio benchmark harness
command -v ip >/dev/null 2>&1 || need+=(iproute2)
command -v unshare >/dev/null 2>&1 || need+=(util-linux)
# liblcm (from the pinned PyPI lcm) links GLib
ls /usr/lib/*/libglib-2.0.so.0 /lib/*/libglib-2.0.so.0 >/dev/null 2>&1 || need+=(libglib2.0-0)
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need[*]}"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

stamp_src=$(cat requirements.txt pyproject.toml | sha256sum | cut -c1-16)
if [ ! -x .venv/bin/python ] || [ "$(cat .venv/.scdd-stamp 2>/dev/null)" != "$stamp_src" ]; then
  echo "setup: creating .venv with the pinned Python packages"
  python3 -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -r requirements.txt
  # scdd itself, editable: the venv runs the checkout's generator and C (nothing is copied)
  .venv/bin/python -m pip install -q --no-deps --no-build-isolation -e .
  echo "$stamp_src" > .venv/.scdd-stamp
fi
