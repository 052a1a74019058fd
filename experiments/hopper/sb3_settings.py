"""The PPO settings Stable-Baselines3 and CleanRL use on Hopper, the ones
ppo_sb3_settings.json gives this repository's PPO: one place for sb3_ppo.py (SB3 on
MuJoCo) and sb3_rapier.py (SB3 on this repository's environment)."""

from stable_baselines3 import PPO


def ppo(env, seed):
    """SB3's PPO on `env` (a VecNormalize'd single environment) with those settings."""
    return PPO(
        "MlpPolicy",
        env,
        n_steps=2048,
        batch_size=64,
        n_epochs=10,
        learning_rate=3e-4,
        ent_coef=0.0,
        clip_range=0.2,
        gae_lambda=0.95,
        gamma=0.99,
        max_grad_norm=0.5,
        vf_coef=0.5,
        seed=seed,
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64])),
        verbose=0,
    )
