"""`mag drive`: a Python Zenoh client plays a vehicle. It replays the observations of an
expert's episode to the controller and gets back, for each, the action mag's own forward pass
(``mag_auv.Policy``, the pass `mag eval` runs) takes on it, memory threaded, within 1e-6, in a
plain run and through a secure run's router with the vehicle's certificate; a message of the
wrong size is refused and counted."""

import json
import signal
import socket
import subprocess
import time

import numpy as np
import pytest
import zenoh

import mag_auv
from conftest import run


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def expert_observations(mag_bin, scratch):
    path = scratch / "drive.magdemo"
    run(mag_bin, "demo", "--scene", "scene1", "--episodes", "1", "--seed", "3", "--out", path)
    return mag_auv.read_demo(str(path))["observations"][:300]


def encode(seq, values):
    return np.uint64(seq).tobytes() + np.asarray(values, dtype="<f4").tobytes()


def decode(payload):
    raw = bytes(payload)
    return int(np.frombuffer(raw[:8], dtype="<u8")[0]), np.frombuffer(raw[8:], dtype="<f4")


def drive(session, run_id, observations, vehicle="auv-1"):
    """Sends each observation, waits for its command; returns the actions."""
    commands = session.declare_subscriber(f"mag/{run_id}/vehicle/{vehicle}/command")
    publisher = session.declare_publisher(f"mag/{run_id}/vehicle/{vehicle}/observation")
    deadline = time.time() + 20
    while not publisher.matching_status.matching:
        assert time.time() < deadline, "mag drive is never seen"
        time.sleep(0.05)
    session.put(f"mag/{run_id}/vehicle/{vehicle}/observation", b"\x00" * 11)  # refused by size
    actions = []
    for seq, obs in enumerate(observations, start=1):
        publisher.put(encode(seq, obs))
        sample, waited = None, time.time() + 10
        while sample is None:
            assert time.time() < waited, f"no command for observation {seq}"
            sample = commands.try_recv()
            if sample is None:
                time.sleep(0.0005)
        got_seq, action = decode(sample.payload.to_bytes())
        assert got_seq == seq
        actions.append(action)
    return np.array(actions)


def expected(policy_path, observations):
    policy = mag_auv.Policy(str(policy_path))
    memory = np.zeros(policy.memory_size, np.float32) if policy.memory_size else None
    out = []
    for obs in observations:
        action, memory = policy.mean_action(np.asarray(obs, np.float32), memory)
        out.append(action)
    return np.array(out)


def stop(process):
    process.send_signal(signal.SIGTERM)
    out, err = process.communicate(timeout=30)
    assert process.returncode == 0, err
    line = next(l for l in out.splitlines() if l.startswith("mag drive: "))
    return json.loads(line.removeprefix("mag drive: "))


def client(config_file=None, endpoint=None, mode="peer"):
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


@pytest.mark.parametrize("name", ["feed_forward_policy", "recurrent_policy"])
def test_a_plain_controller_answers_an_expert_trace_as_the_policy_file(mag_bin, request, name, expert_observations):
    policy = request.getfixturevalue(name)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    p = subprocess.Popen(
        [mag_bin, "drive", "--policy", str(policy), "--run", "drive", "--listen", endpoint],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        with client(endpoint=endpoint) as session:
            got = drive(session, "drive", expert_observations)
    finally:
        stats = stop(p)
    np.testing.assert_allclose(got, expected(policy, expert_observations), rtol=0, atol=1e-6)
    assert stats["commands"] == len(expert_observations)
    assert stats["refused"] == {"size": 1}
    assert stats["vehicles"] == 1


def test_a_secure_controller_answers_a_vehicle_with_its_certificate(mag_bin, scratch, feed_forward_policy, expert_observations):
    certs = scratch / "drive-certs"
    run(mag_bin, "certs", "--out", certs)
    port = free_port()
    endpoint = f"quic/127.0.0.1:{port}"
    router = subprocess.Popen(
        [mag_bin, "router", "--listen", endpoint, "--secure", str(certs / "router")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    controller = None
    try:
        deadline = time.time() + 30
        for line in router.stdout:
            if " listening on " in line:
                break
            assert time.time() < deadline and router.poll() is None, "the router did not start"
        controller = subprocess.Popen(
            [mag_bin, "drive", "--policy", str(feed_forward_policy), "--run", "sdrive", "--secure", str(certs / "controller"),
             "--connect", endpoint],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        with client(certs / "vehicle" / "vehicle.json5", endpoint, mode="client") as session:
            got = drive(session, "sdrive", expert_observations[:50], vehicle="sub-7")
        stats = stop(controller)
        controller = None
    finally:
        if controller is not None:
            controller.kill()
        router.terminate()
        router.wait(timeout=30)
    np.testing.assert_allclose(got, expected(feed_forward_policy, expert_observations[:50]), rtol=0, atol=1e-6)
    assert stats["commands"] == 50
