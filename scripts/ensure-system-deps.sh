#!/usr/bin/env bash
# Installs the Debian packages that later stages need when missing: headless GL for MuJoCo rendering; Cyclone DDS's
# C library, its IDL compiler and a C compiler for the independent DDS peer of tests/test_ros_cyclone_peer.py.
# Does nothing when they are present, so `make` stays idempotent and fast.
set -euo pipefail
packages=(libegl1 libopengl0 libgl1-mesa-dri libosmesa6 cyclonedds-dev cyclonedds-tools gcc libc6-dev)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null; then
  echo "warning: no apt-get; install these packages yourself: ${missing[*]}" >&2
  exit 0
fi
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
echo "installing system packages: ${missing[*]}"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
