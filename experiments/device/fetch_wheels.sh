#!/usr/bin/env bash
# Fetches here (with network) the wheels the GPU machine lacks, for its Python 3.12: .whl/ for every gpu.sh step,
# and with `peer`, .whlpeer/slim/ for bench_peer's MuJoCo Playground. Both folders are git-ignored carry folders.
#   bash experiments/device/fetch_wheels.sh [peer]
set -euo pipefail
cd "$(dirname "$0")/../.."
PLAT=(--no-deps --only-binary=:all: --python-version 3.12 --implementation cp --platform any
      --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
      --platform manylinux2014_x86_64 --platform manylinux1_x86_64)
mkdir -p .whl
# The versions that ran on the GPU image (2026-12-25). A failed download stops the script (pipefail).
for w in mujoco==4.1.0 mujoco-core==4.1.0 mujoco-mjx==4.1.0 brax==0.14.2 trimesh==5.2.5 jaxopt==0.8.5 \
         ml-collections==1.1.0 tensorboardx==2.6.5 glfw==2.11.1 websockets==17.4; do
  python3 -m pip download -q "${PLAT[@]}" -d .whl "$w" 2>&1 | { grep -v "^WARNING: Location" || true; }
done
# mujoco-mjx's wheel carries 6.5 MB of meshes for MJX's own tests; without them the wheels and the working tree fit
# the 64 MiB a device call carries (experiments/device/README.md).
python3 - <<'PY'
import pathlib, zipfile
src = next(pathlib.Path(".whl").glob("mujoco_mjx-*.whl"))
tmp = src.with_suffix(".tmp")
with zipfile.ZipFile(src) as zi, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zo:
  for info in zi.infolist():
    if "/test_data/" in info.filename:
      continue
    data = zi.read(info.filename)
    if info.filename.endswith("RECORD"):
      data = b"\n".join(line for line in data.split(b"\n") if b"/test_data/" not in line)
    zo.writestr(info, data)
tmp.replace(src)
PY
du -sh .whl
if [ "${1:-}" = peer ]; then
  mkdir -p .whlpeer/slim && python3 -m pip download -q "${PLAT[@]}" -d .whlpeer playground==0.2.0 2>&1 \
    | { grep -v "^WARNING: Location" || true; }
  # Playground unpacked, less its images, notebooks and meshes (bench_peer writes stand-ins for the Go1 and Berkeley
  # Humanoid meshes).
  d=$(mktemp -d); python3 -m zipfile -e .whlpeer/playground-0.2.0-py3-none-any.whl "$d"
  find "$d" \( -name "*.png" -o -name "*.ipynb" -o -name "*.obj" \) -delete
  tar cJf .whlpeer/slim/playground-0.2.0-slim.tar.xz -C "$d" . && rm -rf "$d" && du -sh .whlpeer/slim
fi
