#!/usr/bin/env bash
# warp-lang (MuJoCo Warp's runtime, for env.physics_impl=warp) for the GPU machine, which has no network: its wheel
# is 149 MB and one device call carries 64 MiB with the working tree (about 33 MB), so it travels in three parts,
# one per call to the same warm machine (experiments/device/README.md, "MuJoCo Warp"). Run here, in the repo root:
#   bash experiments/device/warp_parts.sh prepare   # once: download, drop the CPU compiler (warp-clang), xz, split
#   bash experiments/device/warp_parts.sh stage K   # before call K (0, 1, 2): .wlparts/ holds part K only
# The last part (13 MB) travels with the wheels of .whl/ that MJX and brax need (19 MB: mujoco imports without its
# viewer wheels, mujoco-studio, mujoco-studio-wasm and pyopengl), so three calls carry all of it: each carries
# [".wlparts"] and runs `bash experiments/device/gpu.sh` (the first two with no step: they only store their part).
# gpu.sh moves the parts to /tmp/wlp there, installs the wheels and unpacks warp into /tmp/wsite once all have come.
set -euo pipefail
PARTS=${WARP_PARTS_DIR:-/tmp/warp_parts}
WARP_VERSION=1.19.0  # the one mujoco-mjx 4.1.0 pins (pyproject.toml, the warp extra)
case "${1:-}" in
  prepare)
    mkdir -p "$PARTS/wheel" "$PARTS/tree"
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
      --platform manylinux_2_28_x86_64 -d "$PARTS/wheel" "warp-lang==$WARP_VERSION"
    (cd "$PARTS/tree" && rm -rf warp* && unzip -q "$PARTS"/wheel/warp_lang-"$WARP_VERSION"-*.whl \
      && rm -rf warp/examples warp/tests warp/bin/warp-clang.so)  # CPU kernels only; the GPU compiles with NVRTC
    tar cf - -C "$PARTS/tree" . | xz -T0 -9 > "$PARTS/warp.tar.xz"
    (cd "$PARTS" && rm -f part_* && split -b 33000000 -d warp.tar.xz part_ && ls -la part_*) ;;
  stage)
    grep -qx "/.wlparts/" .git/info/exclude || echo "/.wlparts/" >> .git/info/exclude
    part="$PARTS/part_$(printf %02d "${2:?part number}")"
    [ -f "$part" ] || { echo "$part: no such part (run prepare first)" >&2; exit 1; }
    rm -rf .wlparts && mkdir .wlparts && cp "$part" .wlparts/
    if [ "$part" = "$(ls "$PARTS"/part_* | tail -1)" ]; then  # the last part: the wheels too, without the viewer's
      ls .whl/*.whl >/dev/null 2>&1 || { echo ".whl/: no wheels (experiments/device/README.md, top)" >&2; exit 1; }
      for w in .whl/*.whl; do case "$w" in *mujoco_studio*|*pyopengl*) ;; *) cp "$w" .wlparts/ ;; esac; done
    fi
    ls -la .wlparts; du -sh .wlparts ;;
  *) echo "usage: $0 prepare | stage K" >&2; exit 2 ;;
esac
