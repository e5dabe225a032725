#!/usr/bin/env bash
# warp-lang (MuJoCo Warp's runtime, for env.physics_impl=warp) for the GPU machine, which has no network: its wheel
# is 149 MB and one device call carries 64 MiB with the working tree (about 33 MB), so it travels in three parts,
# one per call to the same warm machine (experiments/device/README.md, "MuJoCo Warp"). Run here, in the repo root:
#   bash experiments/device/warp_parts.sh prepare   # once: download, drop the CPU compiler (warp-clang), xz, split
#   bash experiments/device/warp_parts.sh stage K   # before call K (0, 1, 2): .wlparts/ holds part K only
# Each call carries [".wlparts"] (the last one also ".whl"); gpu.sh moves the parts to /tmp/wlp there and unpacks
# them into /tmp/wsite once all have come.
set -euo pipefail
PARTS=${WARP_PARTS_DIR:-/tmp/warp_parts}
case "${1:-}" in
  prepare)
    mkdir -p "$PARTS/wheel" "$PARTS/tree"
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
      --platform manylinux_2_28_x86_64 -d "$PARTS/wheel" warp-lang==1.18.0
    (cd "$PARTS/tree" && rm -rf warp* && unzip -q "$PARTS"/wheel/warp_lang-1.18.0-*.whl \
      && rm -rf warp/examples warp/tests warp/bin/warp-clang.so)  # CPU kernels only; the GPU compiles with NVRTC
    tar cf - -C "$PARTS/tree" . | xz -T0 -9 > "$PARTS/warp.tar.xz"
    (cd "$PARTS" && rm -f part_* && split -b 33000000 -d warp.tar.xz part_ && ls -la part_*) ;;
  stage)
    grep -qx "/.wlparts/" .git/info/exclude || echo "/.wlparts/" >> .git/info/exclude
    rm -rf .wlparts && mkdir .wlparts && cp "$PARTS/part_$(printf %02d "${2:?part number}")" .wlparts/ && ls -la .wlparts ;;
  *) echo "usage: $0 prepare | stage K" >&2; exit 2 ;;
esac
