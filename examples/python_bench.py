"""Steps per second through Python: one environment, the vector environment with 64, the Rust
core in the same process, and Gymnasium's own Pendulum-v1 beside mag's, each the median of
`--repeats` runs with uniform random actions.

    python examples/python_bench.py [--steps 200000] [--repeats 5]
"""

import argparse
import statistics
import time

import gymnasium
import numpy as np

import mag_auv
from mag_auv import _native


def single(env, steps, rng):
    env.reset(seed=1)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(steps, *env.action_space.shape)).astype(np.float32)
    t = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t)


def vector(num_envs, steps, rng):
    v = mag_auv.VectorEnv(num_envs, scene="scene1")
    v.reset(seed=1)
    rounds = steps // num_envs
    t = time.perf_counter()
    for _ in range(rounds):
        v.step(rng.uniform(-1, 1, size=(num_envs, 2)).astype(np.float32))
    return rounds * num_envs / (time.perf_counter() - t)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=200_000)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    rng = np.random.default_rng(0)
    rows = {
        "mag scene 1, one environment (AuvTrackingEnv)": lambda: single(mag_auv.AuvTrackingEnv(), a.steps // 4, rng),
        "mag scene 1, VectorEnv of 64": lambda: vector(64, a.steps, rng),
        "mag scene 1, Rust core, 64 environments": lambda: a.steps / _native.core_step_seconds("scene1", 64, a.steps),
        "mag Pendulum-v1, one environment": lambda: single(mag_auv.PendulumEnv(), a.steps // 4, rng),
        "Gymnasium Pendulum-v1, one environment": lambda: single(gymnasium.make("Pendulum-v1").unwrapped, a.steps // 4, rng),
    }
    results = {name: statistics.median(f() for _ in range(a.repeats)) for name, f in rows.items()}
    for name, sps in results.items():
        print(f"{name:48s} {sps:12,.0f} steps/s")
    core = results["mag scene 1, Rust core, 64 environments"]
    print(f"VectorEnv of 64 / Rust core: {results['mag scene 1, VectorEnv of 64'] / core:.2f}")


if __name__ == "__main__":
    main()
