"""mag's PPO with gSDE on Pendulum-v1 against Stable-Baselines3 PPO with the same settings
(`configs/runs/ppo-pendulum-gsde.toml`: 4 envs x 256 steps, 20 epochs, minibatch 64, lr 1e-3,
gamma 0.9, lambda 0.95, no entropy bonus, no value clipping, max_grad_norm 0.5, log_std_init -2,
noise redrawn every 4 steps, 64 x 64 tanh, orthogonal init), 30 000 steps per seed, one thread
each. Both are scored by the mean return of the deterministic policy over 10 episodes.

    python examples/pendulum_vs_sb3.py --mag target/release/mag [--seeds 1 2 3 ...] [--steps 30000]
"""

import argparse
import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

REPO = Path(__file__).resolve().parents[1]


def mag_run(mag, seed, steps, scratch):
    out = Path(scratch) / f"mag-{seed}"
    t = time.perf_counter()
    subprocess.run(
        [mag, "learn", "--config", REPO / "configs/runs/ppo-pendulum-gsde.toml", "--seed", str(seed),
         "--steps", str(steps), "--out", out],
        check=True, capture_output=True,
    )
    wall = time.perf_counter() - t
    s = json.loads((out / "summary.json").read_text())
    return s["evaluation"]["return"]["mean"], s["wall_time_s"], wall


def sb3_run(seed, steps):
    torch.set_num_threads(1)
    env = make_vec_env("Pendulum-v1", n_envs=4, seed=seed)
    model = PPO(
        "MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=20, learning_rate=1e-3, gamma=0.9,
        gae_lambda=0.95, ent_coef=0.0, clip_range_vf=None, max_grad_norm=0.5, use_sde=True,
        sde_sample_freq=4, policy_kwargs={"log_std_init": -2, "ortho_init": True, "activation_fn": torch.nn.Tanh,
        "net_arch": {"pi": [64, 64], "vf": [64, 64]}}, seed=seed, device="cpu", verbose=0,
    )
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t
    test = gymnasium.make("Pendulum-v1")
    returns = []
    for i in range(10):
        obs, _ = test.reset(seed=10_000 * seed + i)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, terminated, truncated, _ = test.step(action)
            total += r
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns)), wall


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mag", required=True, help="the mag binary")
    p.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 11)))
    p.add_argument("--steps", type=int, default=30_000)
    a = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for seed in a.seeds:
            m_ret, m_train, _ = mag_run(a.mag, seed, a.steps, scratch)
            s_ret, s_train = sb3_run(seed, a.steps)
            rows.append((seed, m_ret, m_train, s_ret, s_train))
            print(f"seed {seed}: mag {m_ret:8.1f} ({m_train:5.1f} s)   sb3 {s_ret:8.1f} ({s_train:5.1f} s)", flush=True)
    mean = lambda i: statistics.mean(r[i] for r in rows)
    print(f"mean: mag {mean(1):.1f} in {mean(2):.1f} s of training; sb3 {mean(3):.1f} in {mean(4):.1f} s; "
          f"sb3 / mag time {mean(4) / mean(2):.1f}")


if __name__ == "__main__":
    main()
