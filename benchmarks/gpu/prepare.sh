#!/usr/bin/env bash
# Run HERE (the machine with internet access), once, before benchmarks/gpu/run.sh is sent to a lent
# NVIDIA machine. The device image has Python 3.12, numpy, h5py and pytest but no taichi/trimesh/dill,
# and nothing can be downloaded there: fetch their wheels into .whl/ (git-ignored) so that the device
# call can carry them (`carry: [".whl", "benchmarks/cache/bed.npz"]`, about 60 MiB of the 64 MiB limit).
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p .whl
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 -d .whl taichi==1.7.4 trimesh dill
# the settled 50,000-sphere bed every GPU throughput run starts from (built by bench_throughput.py)
test -f benchmarks/cache/bed.npz || python3 benchmarks/bench_throughput.py prepare
du -ch .whl benchmarks/cache/bed.npz | tail -1
