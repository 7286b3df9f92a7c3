"""Stable-Baselines3 SAC on a mag scene through ``mag_auv``'s vector environment, then the same
tracking test as ``examples/sb3_ppo.py`` (the scene's test starts, 2000-step episodes).

    python examples/sb3_sac.py [--scene scene1] [--steps 100000] [--seed 1] [--json OUT]

The settings are those of mag's ``configs/runs/sac-scene1.toml`` as resolved: 2 x 256 ReLU actor
and critics, replay buffer 2048 transitions, minibatch 128, lr 3e-4 for actor, critics and
temperature, gamma 0.9, tau 0.005, one gradient step every 4 env steps after 1000 random ones,
the temperature tuned from 1.0 towards an entropy of -2, observations normalised and clipped at 5.
"""

import argparse
import json
import time

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecNormalize

from mag_auv.sb3 import Sb3VecEnv
from sb3_ppo import Captures, tracking_test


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
    captures = Captures()
    t = time.perf_counter()
    model.learn(total_timesteps=a.steps, callback=captures)
    wall = time.perf_counter() - t
    env.training = False
    d, reached = tracking_test(model, env, a.scene, a.test_episodes, seed=1_000 + a.seed)
    figures = {
        "implementation": "stable-baselines3 SAC",
        "scene": a.scene,
        "seed": a.seed,
        "steps": a.steps,
        "wall_time_s": round(wall, 1),
        "training_episodes": captures.episodes,
        "training_capture_rate": captures.captures / max(captures.episodes, 1),
        "tracking_mean_distance_m": d,
        "tracking_episodes_reaching_target": reached,
    }
    print(json.dumps(figures, indent=2))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(figures, f, indent=2)


if __name__ == "__main__":
    main()
