"""Bad input raises a Python exception that names it; the interpreter never crashes."""

import gymnasium
import numpy as np
import pytest

import mag_auv


def test_a_bad_scene_name_is_named():
    with pytest.raises(ValueError, match="scene7"):
        gymnasium.make("mag/AuvTracking-v0", scene="scene7")
    with pytest.raises(ValueError, match="scene7"):
        mag_auv.VectorEnv(2, scene="scene7")
    with pytest.raises(ValueError, match="not a pendulum"):
        mag_auv.PendulumEnv("scene1")


def test_a_bad_start_is_named():
    with pytest.raises(ValueError, match="sideways"):
        mag_auv.AuvTrackingEnv(start="sideways")


def test_a_wrong_action_shape_is_named():
    env = mag_auv.AuvTrackingEnv()
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        env.step(np.zeros(3, dtype=np.float32))
    vec = mag_auv.VectorEnv(4)
    vec.reset(seed=1)
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        vec.step(np.zeros((4, 3), dtype=np.float32))


def test_a_non_finite_action_is_named():
    env = mag_auv.AuvTrackingEnv()
    env.reset(seed=1)
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    vec = mag_auv.VectorEnv(2)
    vec.reset(seed=1)
    with pytest.raises(ValueError, match="not finite"):
        vec.step(np.array([[0.0, 0.0], [np.inf, 0.0]], dtype=np.float32))
    # The environment goes on after the refusal.
    env.step(np.zeros(2, dtype=np.float32))


def test_stepping_before_reset_and_bad_files_are_named(tmp_path):
    with pytest.raises(ValueError, match="before reset"):
        mag_auv.VectorEnv(2).step(np.zeros((2, 2), dtype=np.float32))
    missing = tmp_path / "absent.magpol"
    with pytest.raises(ValueError, match="absent.magpol"):
        mag_auv.Policy(str(missing))
    bad = tmp_path / "bad.magdemo"
    bad.write_bytes(b"not a demonstration file")
    with pytest.raises(ValueError, match="bad.magdemo"):
        mag_auv.read_demo(str(bad))


def test_an_observation_of_the_wrong_size_is_named(tmp_path):
    expert = mag_auv.Expert("scene1")
    with pytest.raises(ValueError, match="22 floats"):
        expert(np.zeros(22, dtype=np.float32))
