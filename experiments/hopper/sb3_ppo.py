"""Stable-Baselines3's PPO on gymnasium's Hopper-v5 (or another MuJoCo environment), with
the settings that ppo_sb3_settings.json gives this repository's PPO: the reference that
says whether those settings hop on MuJoCo's physics in 1M steps.

Usage: target/torch-venv/bin/python experiments/hopper/sb3_ppo.py SEED [STEPS] [ENV]
(bench/torch-venv.sh makes target/torch-venv; add mujoco==4.2.0, gymnasium==1.4.0 and
imageio to it). Prints three deterministic episodes: return, length, distance.
"""

import sys

import gymnasium as gym
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_settings import ppo

torch.set_num_threads(1)
seed = int(sys.argv[1])
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 1_000_000
env_id = sys.argv[3] if len(sys.argv) > 3 else "Hopper-v5"
# SB3 normalizes rewards by the running return's spread; this repository's spec scales
# them by a constant instead (the control step, 0.008 s).
env = VecNormalize(make_vec_env(env_id, n_envs=1, seed=seed), gamma=0.99)
model = ppo(env, seed)
model.learn(steps)
env.training = False
evaluation = gym.make(env_id)
for episode in range(3):
    obs, _ = evaluation.reset(seed=100 + episode)
    x0 = evaluation.unwrapped.data.qpos[0]
    total, length = 0.0, 0
    while True:
        action, _ = model.predict(env.normalize_obs(obs), deterministic=True)
        obs, reward, terminated, truncated, _ = evaluation.step(action)
        total += reward
        length += 1
        if terminated or truncated:
            break
    distance = evaluation.unwrapped.data.qpos[0] - x0
    print(f"{env_id} seed {seed} episode {episode}: return {total:.1f}, length {length}, distance {distance:.2f} m")
