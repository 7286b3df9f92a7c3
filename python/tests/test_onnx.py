"""`mag export --onnx`: onnxruntime runs the exported model and agrees with mag's own forward
pass (``mag_auv.Policy``) within 1e-5, for every head and for a recurrent policy over a
64-step sequence with its memory threaded through; ``onnx.checker`` accepts every file."""

import numpy as np
import onnx
import onnxruntime as ort
import pytest

import mag_auv
from conftest import run

TOLERANCE = 1e-5


def export(mag_bin, policy, scratch):
    out = scratch / (policy.parent.name + ".onnx")
    run(mag_bin, "export", "--onnx", policy, out)
    model = onnx.load(str(out))
    onnx.checker.check_model(model, full_check=True)
    meta = {p.key: p.value for p in model.metadata_props}
    return ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]), meta


def observations(n, seed=0):
    """Observations spread over and beyond what the scene produces, so that the normaliser's clip acts too."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, len(mag_auv.OBSERVATION_NAMES))) * 8.0).astype(np.float32)


@pytest.mark.parametrize("name", ["feed_forward_policy", "gsde_policy", "squashed_policy"])
def test_the_onnx_model_acts_as_the_policy_file_within_1e_5(mag_bin, scratch, request, name):
    policy = request.getfixturevalue(name)
    session, meta = export(mag_bin, policy, scratch)
    obs = observations(1000)
    (onnx_actions,) = session.run(["action"], {"obs": obs})
    mag_actions, _ = mag_auv.Policy(str(policy)).mean_actions(obs)
    assert onnx_actions.shape == (1000, 2)
    np.testing.assert_allclose(onnx_actions, mag_actions, rtol=0, atol=TOLERANCE)
    assert meta["mag.observation_layout"].split(",") == mag_auv.OBSERVATION_NAMES
    assert meta["mag.action_names"] == "throttle,steering"
    assert meta["mag.algorithm"] == ("sac" if name == "squashed_policy" else "ppo")
    assert meta["mag.scene"] == "scene1" and len(meta["mag.scene_hash"]) == 16
    assert meta["mag.head"] == {"feed_forward_policy": "gaussian", "gsde_policy": "gsde", "squashed_policy": "squashed"}[name]


def test_a_recurrent_model_threads_its_memory_as_the_policy_file_over_64_steps(mag_bin, scratch, recurrent_policy):
    session, meta = export(mag_bin, recurrent_policy, scratch)
    size = int(meta["mag.memory_size"])
    assert size == 16
    policy = mag_auv.Policy(str(recurrent_policy))
    envs = 1000 // 64 + 1
    onnx_memory = np.zeros((envs, size), np.float32)
    mag_memory = np.zeros((envs, size), np.float32)
    for step in range(64):
        obs = observations(envs, seed=step)
        onnx_actions, onnx_memory = session.run(["action", "memory_out"], {"obs": obs, "memory": onnx_memory})
        mag_actions, mag_memory = policy.mean_actions(obs, mag_memory)
        np.testing.assert_allclose(onnx_actions, mag_actions, rtol=0, atol=TOLERANCE, err_msg=f"step {step}")
        np.testing.assert_allclose(onnx_memory, mag_memory, rtol=0, atol=TOLERANCE, err_msg=f"step {step}")
    assert np.abs(mag_memory).max() > 1e-3, "the memory moved"
