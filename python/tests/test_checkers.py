"""Gymnasium's and Stable-Baselines3's own environment checkers accept every environment."""

import warnings

import gymnasium
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check
from stable_baselines3.common.env_checker import check_env as sb3_check

import mag_auv  # noqa: F401  (registers the environments)

ENVS = [
    ("mag/AuvTracking-v0", {"scene": "scene1"}),
    ("mag/AuvTracking-v0", {"scene": "scene2", "start": "near"}),
    ("mag/AuvTracking-v0", {"scene": "scene3", "start": "mixed"}),
    ("mag/AuvTracking-v0", {"scene": "scene1", "tracking_steps": 300}),
    ("mag/Pendulum-v1", {}),
]


@pytest.mark.parametrize("env_id,kwargs", ENVS)
def test_gymnasium_check_env_passes(env_id, kwargs):
    with warnings.catch_warnings():
        # The positions and velocities have no physical bound: their Box bounds are infinite,
        # which the checker warns about; every other check must pass.
        warnings.filterwarnings("ignore", message=".*infinity.*")
        gymnasium_check(gymnasium.make(env_id, **kwargs).unwrapped, skip_render_check=False)


@pytest.mark.parametrize("env_id,kwargs", ENVS)
def test_stable_baselines3_check_env_passes(env_id, kwargs):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        warnings.filterwarnings("ignore", message=".*unbounded.*")
        sb3_check(gymnasium.make(env_id, **kwargs).unwrapped, warn=True)


def test_rgb_array_frames_show_the_scene():
    env = gymnasium.make("mag/AuvTracking-v0", scene="scene3", render_mode="rgb_array")
    env.reset(seed=4)
    frame = env.render()
    assert frame.shape == (400, 400, 3) and frame.dtype.name == "uint8"
    # Water, walls, four obstacles, the target and the vehicle: many colours, not a blank frame.
    assert len({tuple(p) for p in frame.reshape(-1, 3)[::7]}) >= 5
    env.step(env.action_space.sample())
    assert (env.render() != frame).any(), "the frame did not change after a step"
