#!/usr/bin/env bash
# Makes target/torch-venv with PyTorch and Stable-Baselines3, the peers `gage bench` measures
# in the same run: the training step in PyTorch (bench/torch_step.py), and SB3's PPO and SAC
# on gymnasium's Pendulum-v1 (bench/sb3_rate.py). Only PyPI is reachable from the build machines, so this is PyPI's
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
target/torch-venv/bin/pip install --quiet torch numpy stable-baselines3 gymnasium
target/torch-venv/bin/python -c 'import torch, stable_baselines3 as sb3; print("torch", torch.__version__, "and stable-baselines3", sb3.__version__, "in target/torch-venv")'
