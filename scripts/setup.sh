#!/usr/bin/env bash
# Everything the test suite needs on a fresh machine, and nothing else: the HIL rig (vcan on a
# CAN-capable host, else qemu and its parts) and a Python venv (.venv/) with the independent
# tools the tests compare rmp against (scripts/requirements.txt). Idempotent; quick when done.
# The README's test command runs it first, so `cargo test --workspace` never meets a bare machine.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/hil/setup.sh

# Foxglove's published WebSocket client library (@foxglove/ws-protocol, and ws), pinned in
# tests/node/package.json: the live tests check rmp's server with it (tests/tests/live.rs).
node_dir=tests/node
if ! command -v npm >/dev/null; then
    echo "setup: npm not found; installing nodejs and npm" >&2
    if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq nodejs npm >/dev/null
    else sudo apt-get update -qq && sudo apt-get install -y -qq nodejs npm >/dev/null; fi
fi
if ! cmp -s "$node_dir/package-lock.json" "$node_dir/node_modules/.rmp-installed"; then
    (cd "$node_dir" && npm ci --no-audit --no-fund --loglevel=error)
    cp "$node_dir/package-lock.json" "$node_dir/node_modules/.rmp-installed"
fi
echo "setup: node client ready (@foxglove/ws-protocol $(node -p 'require("./tests/node/node_modules/@foxglove/ws-protocol/package.json").version'))"

venv=.venv
stamp=$venv/.requirements
if [ ! -x "$venv/bin/python3" ]; then
    if ! python3 -m venv "$venv" 2>/dev/null; then
        echo "setup: python3 -m venv failed; installing python3-venv" >&2
        if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
        else sudo apt-get update -qq && sudo apt-get install -y -qq python3-venv >/dev/null; fi
        python3 -m venv "$venv"
    fi
fi
if ! cmp -s scripts/requirements.txt "$stamp"; then
    "$venv/bin/python3" -m pip install -q --disable-pip-version-check -r scripts/requirements.txt
    cp scripts/requirements.txt "$stamp"
fi
echo "setup: python tools ready ($("$venv/bin/python3" --version), $(grep -c '^[a-z]' scripts/requirements.txt) packages)"

# eProsima Fast DDS 2.9 and Fast CDR (Debian's packages; ROS 2's default middleware is built on
# them): the other end of the ROS 2 interop cases that play a node on rmw_fastrtps_cpp
# (tests/fastdds/peer.cpp, hand-written TopicDataTypes over Fast CDR — no fastddsgen — built by
# tests/tests/ros2.rs with g++ into the target directory).
fastdds_pkgs=(libfastrtps-dev libfastcdr-dev g++)
missing=()
for p in "${fastdds_pkgs[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]}" >&2
    if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq "${missing[@]}" >/dev/null
    else sudo apt-get update -qq && sudo apt-get install -y -qq "${missing[@]}" >/dev/null; fi
fi
echo "setup: Fast DDS ready (libfastrtps-dev $(dpkg-query -W -f='${Version}' libfastrtps-dev))"

# urdfdom's check_urdf (Debian's liburdfdom-tools): the C++ URDF parser robot_state_publisher
# and rviz2 load robot descriptions with; `rmp urdf` must pass it (crates/rmp-cli/tests/urdf.rs).
if ! dpkg-query -W -f='${Status}' liburdfdom-tools 2>/dev/null | grep -q 'ok installed'; then
    echo "setup: installing liburdfdom-tools" >&2
    if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq liburdfdom-tools >/dev/null
    else sudo apt-get update -qq && sudo apt-get install -y -qq liburdfdom-tools >/dev/null; fi
fi
echo "setup: check_urdf ready (liburdfdom-tools $(dpkg-query -W -f='${Version}' liburdfdom-tools))"

# The service and package tests (crates/rmp-cli/tests/service_notify.rs, package_deb.rs):
# systemd-analyze (Debian's `systemd` package) checks the units, dpkg-deb and dpkg build and
# install the package into a scratch root, strip (binutils) drops the binary's debug info.
svc_missing=()
command -v systemd-analyze >/dev/null || svc_missing+=(systemd)
command -v strip >/dev/null || svc_missing+=(binutils)
command -v dpkg-deb >/dev/null || svc_missing+=(dpkg)
if [ ${#svc_missing[@]} -gt 0 ]; then
    echo "setup: installing ${svc_missing[*]}" >&2
    if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq "${svc_missing[@]}" >/dev/null
    else sudo apt-get update -qq && sudo apt-get install -y -qq "${svc_missing[@]}" >/dev/null; fi
fi
echo "setup: packaging tools ready ($(systemd-analyze --version | head -1), dpkg $(dpkg-query -W -f='${Version}' dpkg))"
