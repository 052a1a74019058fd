#!/usr/bin/env bash
# Makes target/torch-venv with PyTorch, for the PyTorch figure of `gage bench --only step`
# (bench/torch_step.py). Only PyPI is reachable from the build machines, so this is PyPI's
# default torch wheel; on Linux x86-64 it also pulls NVIDIA's CUDA packages (several GB)
# though the benchmark only runs on the CPU.
#
# Usage: bench/torch-venv.sh
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x target/torch-venv/bin/python ]; then
  python3 -m venv target/torch-venv
fi
target/torch-venv/bin/pip install --quiet --upgrade pip
target/torch-venv/bin/pip install --quiet torch numpy
target/torch-venv/bin/python -c 'import torch; print("torch", torch.__version__, "in target/torch-venv")'
