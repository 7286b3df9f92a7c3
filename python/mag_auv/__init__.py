"""mag from Python: the AUV target-tracking simulator of mag as Gymnasium environments.

The simulator, the expert, demonstration files (``.magdemo``) and policy files (``.magpol``)
are mag's own Rust code (``mag_auv._native``); this package gives them Gymnasium's interfaces:

- ``gymnasium.make("mag/AuvTracking-v0", scene="scene1", start="mixed")``: one AUV scene
  (``scene1``, ``scene2``, ``scene3`` or a scene TOML file);
- ``gymnasium.make("mag/Pendulum-v1")``: mag's copy of Gymnasium's Pendulum-v1;
- ``mag_auv.VectorEnv(num_envs, scene=...)``: many environments stepped together in Rust;
- ``mag_auv.Expert(scene)``, ``mag_auv.read_demo(path)``, ``mag_auv.Policy(path)``.
"""

import gymnasium

from ._native import ACTION_NAMES, Policy, episode_seed, observation_layout, read_demo
from .envs import AuvTrackingEnv, Expert, PendulumEnv, VectorEnv

__all__ = [
    "ACTION_NAMES",
    "AuvTrackingEnv",
    "Expert",
    "PendulumEnv",
    "Policy",
    "VectorEnv",
    "episode_seed",
    "observation_layout",
    "read_demo",
]

OBSERVATION_NAMES = [name for name, _, _ in observation_layout()]

for _id, _entry in [("mag/AuvTracking-v0", "mag_auv.envs:AuvTrackingEnv"), ("mag/Pendulum-v1", "mag_auv.envs:PendulumEnv")]:
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry)
