"""Stable-Baselines3 PPO on a mag scene through ``mag_auv``'s vector environment, then the
tracking test of the trained policy from Python (the scene's test starts, 2000-step episodes).

    python examples/sb3_ppo.py [--scene scene1] [--steps 100000] [--seed 1] [--envs 1] [--tuned] [--json OUT]

The settings are those of mag's ``configs/runs/ppo-scene1.toml`` as resolved (2 x 256 swish
networks, buffer 2048 steps, minibatch 128, 20 epochs, lr 1e-4, gamma 0.9, lambda 0.95, clip 0.2,
entropy 5e-3, value coefficient 0.5, observations normalised and clipped at 5, no gradient
clipping); SB3 has no linear schedule of epsilon and beta, no per-dimension ratio clipping and no
KL stop, so those differ. ``--tuned`` takes ``configs/runs/ppo-tuned-scene1.toml``'s instead (gamma
0.99, lr 3e-4, 10 epochs, and 8 environments unless ``--envs`` says otherwise).
"""

import argparse
import json
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

import mag_auv
from mag_auv.sb3 import Sb3VecEnv


class Captures(BaseCallback):
    """Training episodes and how many ended in a capture."""

    def __init__(self):
        super().__init__()
        self.episodes = 0
        self.captures = 0

    def _on_step(self):
        for info, done in zip(self.locals["infos"], self.locals["dones"]):
            if done:
                self.episodes += 1
                self.captures += int(info.get("captured", False))
        return True


def tracking_test(model, norm, scene, episodes, seed):
    """Mean distance (m) over every step of `episodes` 2000-step tracking episodes, and the
    fraction of them that reached the target."""
    env = mag_auv.AuvTrackingEnv(scene=scene, start="test", tracking_steps=2000)
    distances, captured = [], 0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed if e == 0 else None)
        reached, done = False, False
        while not done:
            action, _ = model.predict(norm.normalize_obs(obs[None])[0], deterministic=True)
            obs, _, terminated, truncated, info = env.step(np.clip(action, -1, 1))
            distances.append(info["distance"])
            reached |= info["captured"]
            done = terminated or truncated
        captured += int(reached)
    return float(np.mean(distances)), captured / episodes


def train_and_test(model, env, a, implementation):
    """Trains `model` for `a.steps`, runs the tracking test, prints the figures (and writes them to
    `a.json`)."""
    captures = Captures()
    t = time.perf_counter()
    model.learn(total_timesteps=a.steps, callback=captures)
    wall = time.perf_counter() - t
    env.training = False
    d, reached = tracking_test(model, env, a.scene, a.test_episodes, seed=1_000 + a.seed)
    figures = {
        "implementation": implementation,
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


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="scene1")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--envs", type=int, default=1)
    p.add_argument("--test-episodes", type=int, default=10)
    p.add_argument("--tuned", action="store_true", help="the settings of ppo-tuned-scene1.toml")
    p.add_argument("--json", help="write the figures to this file")
    a = p.parse_args()
    if a.tuned and a.envs == 1:
        a.envs = 8
    gamma, learning_rate, epochs = (0.99, 3e-4, 10) if a.tuned else (0.9, 1e-4, 20)
    torch.set_num_threads(1)
    env = VecNormalize(Sb3VecEnv(a.envs, scene=a.scene), norm_obs=True, norm_reward=False, clip_obs=5.0)
    env.seed(a.seed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=2048 // a.envs,
        batch_size=128,
        n_epochs=epochs,
        learning_rate=learning_rate,
        gamma=gamma,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=5e-3,
        vf_coef=0.5,
        max_grad_norm=1e9,
        policy_kwargs={"net_arch": {"pi": [256, 256], "vf": [256, 256]}, "activation_fn": torch.nn.SiLU},
        seed=a.seed,
        device="cpu",
        verbose=0,
    )
    train_and_test(model, env, a, "stable-baselines3 PPO" + (" (tuned)" if a.tuned else ""))


if __name__ == "__main__":
    main()
