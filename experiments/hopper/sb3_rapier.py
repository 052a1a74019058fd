"""Stable-Baselines3's PPO on this repository's own environment of a job spec (rapier's
physics, the spec's task), with the settings sb3_ppo.py uses on MuJoCo: the control that
says whether SB3 hops where this repository's PPO stands.

Usage: target/torch-venv/bin/python experiments/hopper/sb3_rapier.py SEED STEPS SPEC MODEL
after `cargo build --release --example spec_env` (`SPEC_ENV` names another build of it).
Prints the mean training episode every 51,200 steps, then three deterministic episodes:
return (gymnasium's, the spec's weights divided by the control step), length.
"""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_settings import ppo

SERVER = os.environ.get("SPEC_ENV") or os.path.join(
    os.environ.get("CARGO_TARGET_DIR", "target"), "release/examples/spec_env"
)


class SpecEnv(gym.Env):
    """One copy of the spec's environment in a `spec_env` process; its own episode
    length and resets (a timed-out episode is `truncated`)."""

    def __init__(self, spec, model, obs_dim, action_dim, scale):
        self.server = subprocess.Popen(
            [SERVER, spec, model], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)
        self.obs_dim, self.scale, self.next_obs = obs_dim, scale, None

    def ask(self, line):
        self.server.stdin.write(line + "\n")
        self.server.stdin.flush()
        return np.array(self.server.stdout.readline().split(), dtype=np.float64)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None or self.next_obs is None:
            self.next_obs = self.ask(f"reset {seed or 0}")
        return self.next_obs, {}

    def step(self, action):
        action = np.clip(action, -1.0, 1.0)
        v = self.ask("step " + " ".join(str(float(a)) for a in action))
        reward, terminated, truncated = v[0] / self.scale, bool(v[1]), bool(v[2])
        ended_on, self.next_obs = v[3 : 3 + self.obs_dim], v[3 + self.obs_dim :]
        return ended_on, reward, terminated, truncated, {}


def main():
    seed, steps, spec, model = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
    torch.set_num_threads(1)
    # The hopper's spec scales gymnasium's rewards by the control step; SB3 sees them unscaled.
    scale = 0.008
    probe = SpecEnv(spec, model, 0, 0, scale)
    obs_dim, action_dim = (int(d) for d in probe.ask("dims"))
    probe.server.kill()
    make = lambda: Monitor(SpecEnv(spec, model, obs_dim, action_dim, scale))
    env = VecNormalize(DummyVecEnv([make]), gamma=0.99)
    env.seed(seed)
    agent = ppo(env, seed)

    class Progress(BaseCallback):
        def _on_rollout_end(self):
            episodes = list(self.model.ep_info_buffer)
            if episodes and self.num_timesteps % 51200 == 0:
                r = np.mean([e["r"] for e in episodes])
                n = np.mean([e["l"] for e in episodes])
                print(f"{self.num_timesteps} steps: episodes return {r:.0f}, length {n:.0f}", flush=True)

        def _on_step(self):
            return True

    agent.learn(steps, callback=Progress())
    env.training = False
    evaluation = SpecEnv(spec, model, obs_dim, action_dim, scale)
    for episode in range(3):
        obs, _ = evaluation.reset(seed=100 + episode)
        total, length = 0.0, 0
        while True:
            action, _ = agent.predict(env.normalize_obs(obs), deterministic=True)
            obs, reward, terminated, truncated, _ = evaluation.step(action)
            total, length = total + reward, length + 1
            if terminated or truncated:
                break
        print(f"seed {seed} episode {episode}: return {total:.1f}, length {length}", flush=True)


main()
