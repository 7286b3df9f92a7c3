"""Stable-Baselines3 SAC on a mag scene through ``mag_auv``'s vector environment, then the same
tracking test as ``examples/sb3_ppo.py`` (the scene's test starts, 2000-step episodes).

    python examples/sb3_sac.py [--scene scene1] [--steps 100000] [--seed 1] [--json OUT]

The settings are those of mag's ``configs/runs/sac-scene1.toml`` as resolved: 2 x 256 ReLU actor
and critics, replay buffer 2048 transitions, minibatch 128, lr 3e-4 for actor, critics and
temperature, gamma 0.9, tau 0.005, one gradient step every 4 env steps after 1000 random ones,
the temperature tuned from 1.0 towards an entropy of -2, observations normalised and clipped at 5.
"""

import argparse

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecNormalize

from mag_auv.sb3 import Sb3VecEnv
from sb3_ppo import train_and_test


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="scene1")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--test-episodes", type=int, default=10)
    p.add_argument("--json", help="write the figures to this file")
    a = p.parse_args()
    torch.set_num_threads(1)
    env = VecNormalize(Sb3VecEnv(1, scene=a.scene), norm_obs=True, norm_reward=False, clip_obs=5.0)
    env.seed(a.seed)
    model = SAC(
        "MlpPolicy",
        env,
        buffer_size=2048,
        batch_size=128,
        learning_rate=3e-4,
        gamma=0.9,
        tau=0.005,
        train_freq=4,
        gradient_steps=1,
        learning_starts=1000,
        ent_coef="auto_1.0",
        target_entropy=-2.0,
        policy_kwargs={"net_arch": [256, 256], "activation_fn": torch.nn.ReLU},
        seed=a.seed,
        device="cpu",
        verbose=0,
    )
    train_and_test(model, env, a, "stable-baselines3 SAC")

if __name__ == "__main__":
    main()
