"""Shared fixtures: the `mag` binary the Rust test harness names (`MAG_BIN`), and policy files
trained by it once per session."""

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def mag_bin() -> str:
    path = os.environ.get("MAG_BIN") or shutil.which("mag")
    if not path:
        pytest.fail("MAG_BIN names no mag binary (tests/python_package.rs sets it)")
    return path


@pytest.fixture(scope="session")
def scratch():
    d = Path(tempfile.mkdtemp(prefix="mag-python-"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def run(*args) -> str:
    p = subprocess.run([str(a) for a in args], capture_output=True, text=True)
    assert p.returncode == 0, f"{args}: {p.stdout}{p.stderr}"
    return p.stdout


def _policy(mag_bin, scratch, name, extra, config="ppo-scene1.toml", sets=()):
    """A policy for scene 1 after a short training (its weights need only be a policy's)."""
    cfg = scratch / f"{name}.toml"
    cfg.write_text((REPO / "configs/runs" / config).read_text() + extra)
    out = scratch / name
    args = [a for s in sets for a in ("--set", s)]
    run(mag_bin, "learn", "--config", cfg, "--steps", "2048", "--seed", "5", "--eval-episodes", "0", "--out", out, *args)
    return out / "policy.magpol"


@pytest.fixture(scope="session")
def feed_forward_policy(mag_bin, scratch):
    return _policy(mag_bin, scratch, "ff", "")


@pytest.fixture(scope="session")
def recurrent_policy(mag_bin, scratch):
    return _policy(mag_bin, scratch, "memory", "\n[ppo.memory]\nsize = 16\nsequence_length = 16\n")


@pytest.fixture(scope="session")
def gsde_policy(mag_bin, scratch):
    return _policy(mag_bin, scratch, "gsde", "", sets=("ppo.exploration=gsde", "ppo.max_grad_norm=0.5"))


@pytest.fixture(scope="session")
def squashed_policy(mag_bin, scratch):
    """SAC's tanh-squashed head."""
    return _policy(mag_bin, scratch, "sac", "", config="sac-scene1.toml", sets=("sac.warmup_steps=512",))
