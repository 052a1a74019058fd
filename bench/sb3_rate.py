"""Stable-Baselines3's training rate on gymnasium's Pendulum-v1, in the settings of `gage
bench`'s PPO and SAC figures, on the CPU:

- ppo: 32 environments (DummyVecEnv) x 64 steps a rollout, 5 epochs of 4 minibatches
  (512), actor and critic [64, 64] with ELU;
- sac: 1 environment, batch 256, one gradient step per environment step after 256 random
  steps, actor and critics [64, 64] and [512, 512] with ReLU (SB3's default, as ours).

Each figure is environment steps per second of `learn()` over about `--seconds`, after a
warm-up past SAC's first 256 steps (ours is timed past them too). Prints one JSON object a line, as `gage bench
--json` does: {"name": "sb3.ppo.pendulum.env_steps_per_s", "value": ..., "unit":
"steps/s", "stable_baselines3": <version>, "torch": <version>}.

Usage: target/torch-venv/bin/python bench/sb3_rate.py ppo|sac [--seconds S]
(bench/torch-venv.sh makes target/torch-venv.)
"""

import argparse
import json
import time

import gymnasium as gym
import stable_baselines3 as sb3
import torch
from stable_baselines3.common.env_util import make_vec_env


def steps_per_second(model, seconds, warm_up, probe):
    """Environment steps per second of model.learn() over about `seconds`, after
    `warm_up` steps and a timed `probe` that sizes the run."""
    model.learn(warm_up)
    # PPO's learn() rounds up to whole rollouts.
    start, before = time.perf_counter(), model.num_timesteps
    model.learn(probe, reset_num_timesteps=False)
    probe = (model.num_timesteps - before) / (time.perf_counter() - start)
    start, before = time.perf_counter(), model.num_timesteps
    model.learn(max(1, int(probe * seconds)), reset_num_timesteps=False)
    return (model.num_timesteps - before) / (time.perf_counter() - start)


def figure(name, value):
    line = {
        "name": name,
        "value": value,
        "unit": "steps/s",
        "stable_baselines3": sb3.__version__,
        "torch": torch.__version__,
    }
    print(json.dumps(line), flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("algorithm", choices=["ppo", "sac"])
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    if args.algorithm == "ppo":
        env = make_vec_env("Pendulum-v1", n_envs=32, seed=1)
        model = sb3.PPO(
            "MlpPolicy",
            env,
            n_steps=64,
            batch_size=512,
            n_epochs=5,
            policy_kwargs={"net_arch": {"pi": [64, 64], "vf": [64, 64]}, "activation_fn": torch.nn.ELU},
            device="cpu",
            seed=1,
        )
        figure("sb3.ppo.pendulum.env_steps_per_s", steps_per_second(model, args.seconds, 32 * 64, 32 * 64))
        return
    for hidden in [64, 512]:
        model = sb3.SAC(
            "MlpPolicy",
            gym.make("Pendulum-v1"),
            batch_size=256,
            learning_starts=256,
            train_freq=1,
            gradient_steps=1,
            policy_kwargs={"net_arch": [hidden, hidden]},
            device="cpu",
            seed=1,
        )
        rate = steps_per_second(model, args.seconds, 320, 64)
        figure(f"sb3.sac.pendulum.{hidden}x{hidden}.env_steps_per_s", rate)


if __name__ == "__main__":
    main()
