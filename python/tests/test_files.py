"""Demonstration files read into numpy arrays, as mag wrote them."""

import numpy as np

import mag_auv

from conftest import run


def test_a_demonstration_file_reads_into_arrays_that_replay_its_episodes(mag_bin, scratch):
    path = scratch / "demo.magdemo"
    run(mag_bin, "demo", "--scene", "scene1", "--episodes", "3", "--seed", "7", "--out", path)
    d = mag_auv.read_demo(str(path))
    n = len(d["rewards"])
    assert d["observations"].shape == (n, 23) and d["actions"].shape == (n, 2)
    assert d["episodes"] == 3 and int((d["terminated"] | d["truncated"]).sum()) == 3
    env = mag_auv.AuvTrackingEnv("scene1")
    assert d["scene"] == "scene1" and d["scene_hash"] == env.config_hash
    assert np.isfinite(d["observations"]).all() and (np.abs(d["actions"]) <= 1).all()
