#!/usr/bin/env bash
# Prepares a Debian/Ubuntu host for the hardware-in-the-loop suite (tests/tests/hil.rs).
#
# - Where the kernel has CAN (a laptop, a robot's computer): loads vcan and brings up vcan0, so the
#   suite runs directly on the host.
# - Everywhere else: installs what the harness needs to boot its VM instead: qemu-system-x86
#   (software emulation is enough), busybox-static, cpio and the decompressors, and makes sure apt
#   knows the current kernel package (the harness fetches it itself, into .hil-cache/).
# Idempotent and quick when everything is already there. Needs root (or sudo) only to install.
set -euo pipefail

as_root() {
    if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
        echo "hil setup: need root for: $*" >&2; return 1; fi
}

# 1. A host vcan interface, when the kernel can have one.
if [ ! -e /sys/class/net/vcan0 ]; then
    if as_root modprobe vcan 2>/dev/null; then
        as_root ip link add dev vcan0 type vcan && echo "hil setup: created vcan0"
    fi
fi
if [ -e /sys/class/net/vcan0 ]; then
    as_root ip link set vcan0 up
    echo "hil setup: vcan0 is up: the HIL suite runs on this host"
    exit 0
fi
echo "hil setup: no CAN in this kernel ($(uname -r)): preparing the VM path"

# 2. The VM path's tools.
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
dpkg-query -W -f='${Status}' busybox-static 2>/dev/null | grep -q 'install ok installed' \
    || need+=(busybox-static)
command -v cpio >/dev/null || need+=(cpio)
command -v xz >/dev/null || need+=(xz-utils)
command -v zstd >/dev/null || need+=(zstd)
updated=0
if [ ${#need[@]} -gt 0 ]; then
    echo "hil setup: installing ${need[*]}"
    as_root apt-get update -qq
    updated=1
    as_root env DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

# 3. apt must be able to name the current kernel package (the harness never pins a version).
if ! apt-cache depends linux-image-amd64 2>/dev/null | grep -q 'Depends: linux-image-'; then
    [ "$updated" = 1 ] || as_root apt-get update -qq
fi
kernel=$(apt-cache depends linux-image-amd64 2>/dev/null | sed -n 's/^ *Depends: \(linux-image-.*\)/\1/p' | head -n1)
echo "hil setup: ready (qemu $(qemu-system-x86_64 --version | sed -n '1s/.*version \([^ ]*\).*/\1/p'), kernel package ${kernel:-unknown})"
