#!/usr/bin/env bash
# This repository's PPO on gymnasium's hopper.xml (rapier) with Stable-Baselines3's Hopper
# settings, seeds 1-4, 1M steps each; then SB3's PPO on MuJoCo's Hopper-v5 with the same
# settings, seeds 1-2; then SB3's PPO with them on this repository's own hopper (rapier),
# seeds 1-2. Prints each run's deterministic return and distance (SB3 on rapier: return
# and length; standing scores about 1 a step).
# Usage, from the repository's root after `cargo build --release --bin gage --example
# spec_env`, scripts/test's venv and bench/torch-venv.sh: bash experiments/hopper/run.sh
set -euo pipefail
assets=target/py-venv/lib/python3.11/site-packages/gymnasium/envs/mujoco/assets
out=experiments/hopper/results
mkdir -p "$out"
for seed in 1 2 3 4; do
  python3 -c "import json, sys; d = json.load(open('experiments/hopper/ppo_sb3_settings.json')); d['seed'] = $seed; json.dump(d, sys.stdout)" > "$out/seed$seed.json"
  "${CARGO_TARGET_DIR:-target}/release/gage" train "$out/seed$seed.json" --model "$assets/hopper.xml" --out "$out/seed$seed" --quiet
  python3 -c "import json; s = json.load(open('$out/seed$seed/summary.json')); print('rapier seed $seed: deterministic return', round(s['deterministic_return'] / 0.008), '(unscaled), last training episodes', round(dict(s['task_metrics'])['distance'], 2), 'm')"
done
target/torch-venv/bin/pip install --quiet "mujoco==4.2.0" "gymnasium==1.4.0" imageio
for seed in 1 2; do
  target/torch-venv/bin/python experiments/hopper/sb3_ppo.py $seed
done
for seed in 1 2; do
  target/torch-venv/bin/python experiments/hopper/sb3_rapier.py $seed 1000000 \
    experiments/hopper/ppo_sb3_settings.json "$assets/hopper.xml"
done
