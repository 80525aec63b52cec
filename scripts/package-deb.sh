#!/usr/bin/env bash
# Builds the Debian package rmp_<version>_amd64.deb from a staged tree with dpkg-deb:
#   /usr/bin/rmp                            the binary (debug info stripped)
#   /lib/systemd/system/rmp.service, rmp@.service
#   /lib/udev/rules.d/99-segway-rmp.rules   the README's USB rule
#   /usr/lib/sysusers.d/rmp.conf            the service user rmp (in dialout)
#   /etc/rmp/rmp.toml, /etc/rmp/rmp.env     conffiles: `rmp config print-default`, the bus
#   /usr/share/man/man1/rmp*.1.gz           man pages generated from clap (`rmp generate man`)
#   bash, zsh and fish completions          `rmp generate completions SHELL`
#   /usr/share/rmp/foxglove-layout.json     examples/foxglove-layout.json
#   /usr/share/rmp/doctor.schema.json       the schema of `rmp doctor --json`
#
# Usage: scripts/package-deb.sh [--binary PATH] [--out DIR]
#   --binary PATH  package this rmp binary (default: build `cargo build --release -p rmp-cli`)
#   --out DIR      where the .deb goes (default: target/debian, under CARGO_TARGET_DIR if set)
# RMP_DEB_COMPRESSION=gzip packs faster (the test's choice; default xz).
# Prints the path of the .deb on its last line.
set -euo pipefail
cd "$(dirname "$0")/.."

binary=
out=
while [ $# -gt 0 ]; do
    case "$1" in
        --binary) binary=$2; shift 2 ;;
        --out) out=$2; shift 2 ;;
        *) echo "package-deb: unknown argument $1 (usage: $0 [--binary PATH] [--out DIR])" >&2; exit 2 ;;
    esac
done
target=${CARGO_TARGET_DIR:-target}
# Depends: the binary links libc.so.6 (symbols up to GLIBC_2.35, `objdump -T`), libm and
# libgcc_s; `rmp doctor` runs `ip`.
if [ -z "$binary" ]; then
    cargo build --release --locked -p rmp-cli >&2
    binary=$target/release/rmp
fi
[ -x "$binary" ] || { echo "package-deb: $binary is not an executable" >&2; exit 1; }
out=${out:-$target/debian}
version=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -1)
arch=$(dpkg --print-architecture)
[ -n "$version" ] || { echo "package-deb: no version in Cargo.toml" >&2; exit 1; }

stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
d=$stage/root
install -d "$d/DEBIAN" "$d/usr/bin" "$d/lib/systemd/system" "$d/lib/udev/rules.d" \
    "$d/usr/lib/sysusers.d" "$d/etc/rmp" "$d/usr/share/man/man1" "$d/usr/share/rmp" \
    "$d/usr/share/doc/rmp" "$d/usr/share/bash-completion/completions" \
    "$d/usr/share/zsh/vendor-completions" "$d/usr/share/fish/vendor_completions.d"

if command -v strip >/dev/null; then
    strip --strip-debug -o "$d/usr/bin/rmp" "$binary"
    chmod 755 "$d/usr/bin/rmp"
else
    install -m 755 "$binary" "$d/usr/bin/rmp"
fi
rmp=$d/usr/bin/rmp
install -m 644 packaging/rmp.service packaging/rmp@.service "$d/lib/systemd/system/"
install -m 644 packaging/99-segway-rmp.rules "$d/lib/udev/rules.d/"
install -m 644 packaging/sysusers.conf "$d/usr/lib/sysusers.d/rmp.conf"
install -m 644 packaging/rmp.env "$d/etc/rmp/rmp.env"
"$rmp" config print-default > "$d/etc/rmp/rmp.toml"
"$rmp" config check "$d/etc/rmp/rmp.toml" >&2
"$rmp" generate man "$stage/man"
for page in "$stage"/man/*.1; do gzip -9n < "$page" > "$d/usr/share/man/man1/$(basename "$page").gz"; done
"$rmp" generate completions bash > "$d/usr/share/bash-completion/completions/rmp"
"$rmp" generate completions zsh > "$d/usr/share/zsh/vendor-completions/_rmp"
"$rmp" generate completions fish > "$d/usr/share/fish/vendor_completions.d/rmp.fish"
install -m 644 examples/foxglove-layout.json "$d/usr/share/rmp/foxglove-layout.json"
install -m 644 crates/rmp-cli/assets/doctor.schema.json "$d/usr/share/rmp/doctor.schema.json"
cat > "$d/usr/share/doc/rmp/copyright" <<EOF
Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/
Upstream-Name: rmp
Files: *
License: MIT or Apache-2.0
EOF
install -m 755 packaging/debian/postinst packaging/debian/prerm packaging/debian/postrm "$d/DEBIAN/"
printf '/etc/rmp/rmp.toml\n/etc/rmp/rmp.env\n' > "$d/DEBIAN/conffiles"
size_kib=$(du -sk --exclude=DEBIAN "$d" | cut -f1)
cat > "$d/DEBIAN/control" <<EOF
Package: rmp
Version: $version
Architecture: $arch
Maintainer: rmp developers <rmp@example.invalid>
Installed-Size: $size_kib
Depends: libc6 (>= 2.35), libgcc-s1, iproute2
Recommends: can-utils, systemd
Section: misc
Priority: optional
Homepage: https://example.invalid/rmp
Description: control runtime for the Segway RMP
 rmp drives a Segway RMP-100 over SocketCAN or its USB link at 100 Hz: a
 supervisor, controllers, an MCAP log, a Foxglove live view and a ROS 2
 bridge. The package ships the systemd units (rmp.service, rmp@.service),
 the udev rule of the robot's USB link, man pages and shell completions.
 It neither enables nor starts the service: starting it arms a robot.
EOF
mkdir -p "$out"
deb=$out/rmp_${version}_${arch}.deb
dpkg-deb --root-owner-group "-Z${RMP_DEB_COMPRESSION:-xz}" --build "$d" "$deb" >&2
echo "$deb"
