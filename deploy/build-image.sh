#!/usr/bin/env bash
# Builds the `mag` image without pulling anything: the release binary, the shared libraries it
# links (as `ldd` resolves them here) and the run configs, on an empty (`scratch`) base.
# MAG_BIN: a binary already built (the tests' own); default: `cargo build --release` here.
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${MAG_BIN:-target/release/mag}"
if [ -z "${MAG_BIN:-}" ]; then
  cargo build --release --bin mag
fi
root=deploy/rootfs
rm -rf "$root"
mkdir -p "$root/etc/mag" "$root/runs" "$root/tmp"
cp "$bin" "$root/mag"
# The dynamic loader and every library, at the paths the binary expects.
for lib in $(ldd "$bin" | grep -o '/[^ ]*'); do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
# Figures use fontconfig; an image without fonts can still train and evaluate.
cp configs/runs/*.toml "$root/etc/mag/"
docker build -t mag:latest -f deploy/Dockerfile deploy
rm -rf "$root"
