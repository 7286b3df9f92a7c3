"""Python steps mag's simulator exactly as mag does: an expert episode and a policy's equal
`mag eval --trace` bit for bit, the vector environment equals single ones across autoresets,
and Pendulum-v1 equals Gymnasium's own."""

import csv

import gymnasium
import numpy as np
import pytest

import mag_auv

from conftest import run

STEPS = 300


def trace(mag_bin, scratch, name, policy, scene="scene1", seed=5, episodes=2):
    """`mag eval --trace` rows by episode: throttle, steering, auv_x, auv_y, distance as float32."""
    path = scratch / f"{name}.csv"
    run(mag_bin, "eval", "--scene", scene, "--policy", policy, "--episodes", episodes, "--steps", STEPS, "--seed", seed, "--trace", path)
    rows = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            fields = ("throttle", "steering", "auv_x", "auv_y", "distance")
            rows.setdefault(int(r["episode"]), []).append(np.array([np.float32(r[k]) for k in fields]))
    return rows


def python_episodes(act, reset, scene="scene1", seed=5, episodes=2):
    """The same episodes stepped from Python: the tracking test's starts and length."""
    env = mag_auv.AuvTrackingEnv(scene=scene, start="test", tracking_steps=STEPS)
    out = {}
    for e in range(episodes):
        obs, _ = env.reset(seed=seed if e == 0 else None)
        reset()
        rows = []
        for _ in range(STEPS):
            action = act(obs)
            obs, _, terminated, truncated, info = env.step(action)
            state = env.unwrapped._env.render_state()
            x, y, _ = state["vehicle"]
            rows.append(np.array([action[0], action[1], x, y, info["distance"]], dtype=np.float32))
            assert not terminated
        assert truncated
        out[e] = rows
    return out


def assert_same(ours, theirs):
    assert ours.keys() == theirs.keys()
    for e in ours:
        assert len(ours[e]) == len(theirs[e]) == STEPS
        for i, (a, b) in enumerate(zip(ours[e], theirs[e])):
            assert np.array_equal(a, b), f"episode {e} step {i + 1}: python {a} against mag eval {b}"


@pytest.mark.parametrize("scene", ["scene1", "scene2"])
def test_a_seeded_expert_episode_equals_mag_eval_bit_for_bit(mag_bin, scratch, scene):
    expert = mag_auv.Expert(scene)
    ours = python_episodes(expert, expert.reset, scene=scene)
    assert_same(ours, trace(mag_bin, scratch, f"expert-{scene}", "expert", scene=scene))


@pytest.mark.parametrize("which", ["feed_forward_policy", "recurrent_policy"])
def test_a_policy_files_actions_equal_the_rust_forward_pass(mag_bin, scratch, which, request):
    path = request.getfixturevalue(which)
    policy = mag_auv.Policy(str(path))
    memory = [np.zeros(policy.memory_size, dtype=np.float32)]

    def act(obs):
        action, memory[0] = policy.mean_action(obs, memory[0])
        return action

    def reset():
        memory[0] = np.zeros(policy.memory_size, dtype=np.float32)

    ours = python_episodes(act, reset)
    assert_same(ours, trace(mag_bin, scratch, which, path))
    if policy.memory_size:
        assert np.abs(memory[0]).max() > 0, "a recurrent policy's memory stayed zero"


def test_a_batch_of_observations_gives_each_ones_action(recurrent_policy):
    policy = mag_auv.Policy(str(recurrent_policy), seed=3)
    obs = np.random.default_rng(1).normal(size=(33, 23)).astype(np.float32)
    batch, memories = policy.mean_actions(obs)
    for i in range(len(obs)):
        one, memory = policy.mean_action(obs[i])
        np.testing.assert_allclose(batch[i], one, atol=1e-6)
        np.testing.assert_allclose(memories[i], memory, atol=1e-6)
    sampled, log_probs, _ = policy.sample(obs)
    assert sampled.shape == (33, 2) and np.isfinite(log_probs).all()
    again, _, _ = mag_auv.Policy(str(recurrent_policy), seed=3).sample(obs)
    assert np.array_equal(sampled, again), "the same seed sampled other actions"


def test_the_vector_environment_equals_single_environments_across_autoresets():
    n, seed, steps = 3, 11, 2500
    vec = mag_auv.VectorEnv(n, scene="scene1")
    singles = [mag_auv.AuvTrackingEnv(scene="scene1", env_index=k) for k in range(n)]
    obs = vec.reset(seed=seed)[0]
    single_obs = [env.reset(seed=seed)[0] for env in singles]
    rng = np.random.default_rng(0)
    ended = 0
    for step in range(steps):
        for k in range(n):
            assert np.array_equal(obs[k], single_obs[k]), f"step {step}, environment {k}"
        actions = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
        actions[:, 0] = 1.0  # full throttle: episodes end in captures and by the step limit
        obs, rewards, terminated, truncated, info = vec.step(actions)
        for k, env in enumerate(singles):
            o, r, te, tr, _ = env.step(actions[k])
            assert (np.float32(r), te, tr) == (np.float32(rewards[k]), terminated[k], truncated[k])
            if te or tr:
                ended += 1
                assert info["_final_obs"][k] and np.array_equal(info["final_obs"][k], o)
                o, _ = env.reset()
            single_obs[k] = o
    assert ended >= n, f"only {ended} episodes ended: the test crossed no autoreset"


def test_pendulum_equals_gymnasiums_own_pendulum_step_for_step():
    theirs = gymnasium.make("Pendulum-v1").unwrapped
    ours = mag_auv.PendulumEnv()
    rng = np.random.default_rng(2)
    for episode in range(5):
        their_obs, _ = theirs.reset(seed=episode)
        theta, theta_dot = theirs.state
        our_obs = ours.set_state(theta, theta_dot)
        np.testing.assert_allclose(our_obs, their_obs, atol=1e-6)
        for step in range(200):
            # Torques on a grid of 2^-10: Gymnasium computes parts of the step in float32 (NumPy
            # 2's scalar rules), which then lose nothing.
            torque = np.array([np.round(rng.uniform(-2, 2) * 1024) / 1024], dtype=np.float32)
            their_obs, their_r, _, their_trunc, _ = theirs.step(torque)
            our_obs, our_r, _, our_trunc, _ = ours.step(torque)
            np.testing.assert_allclose(our_obs, their_obs, atol=1e-6, err_msg=f"episode {episode} step {step}")
            assert abs(our_r - float(their_r)) <= 1e-6, (episode, step, our_r, their_r)
        assert our_trunc, "mag's pendulum truncates after 200 steps"
