"""Gymnasium environments over mag's simulator (``mag_auv._native``)."""

from __future__ import annotations

import os

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from . import _native
from .render import top_view

_SEED_RANGE = 2**63
# "human" rendering opens a window: offered only where there is a display to open it on.
_DISPLAY = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _auv_spaces():
    layout = _native.observation_layout()
    low = np.array([lo for _, lo, _ in layout], dtype=np.float32)
    high = np.array([hi for _, _, hi in layout], dtype=np.float32)
    observation = spaces.Box(low=low, high=high, dtype=np.float32)
    action = spaces.Box(low=-1.0, high=1.0, shape=(len(_native.ACTION_NAMES),), dtype=np.float32)
    return observation, action


def _action(action, shape) -> np.ndarray:
    """``action`` as the contiguous float32 array the simulator takes, its shape checked."""
    a = np.ascontiguousarray(action, dtype=np.float32)
    if a.shape != tuple(shape):
        raise ValueError(f"action of shape {a.shape}: this environment takes {tuple(shape)}")
    return a


class _Seeded:
    """Episode seeds as mag draws them: a reset with ``seed=s`` starts episode 0 of run seed
    ``s`` for environment ``env_index``, each later reset the next episode, so a seeded
    environment repeats ``mag eval --seed s`` episode by episode."""

    def __init__(self, env_index: int):
        if env_index < 0:
            raise ValueError(f"env_index must be at least 0, not {env_index}")
        self.env_index = env_index
        self.base = None
        self.episode = 0

    def next(self, seed, np_random) -> int:
        if seed is not None:
            self.base, self.episode = int(seed), 0
        elif self.base is None:
            self.base, self.episode = int(np_random.integers(0, _SEED_RANGE)), 0
        s = _native.episode_seed(self.base, self.env_index, self.episode)
        self.episode += 1
        return s


class AuvTrackingEnv(gymnasium.Env):
    """One AUV scene of the paper: the vehicle must reach and follow a target circling the pool.

    ``scene``: ``scene1`` (plain), ``scene2`` (ocean current), ``scene3`` (four obstacles) or a
    scene TOML file. ``start``: ``far``, ``near``, ``mixed`` or ``test`` (the scene's test starts);
    default the scene's own. ``tracking_steps``: episodes as in the tracking test (nothing
    terminates, truncated after that many steps) instead of training episodes (capture and
    collision terminate, the scene's step limit truncates). ``env_index``: which environment of
    a run this is (``VectorEnv``'s environment ``k`` is ``env_index=k``).

    Observations are ``observation_names`` (the layout of mag's ``protocol/src/spaces.rs``);
    actions are (throttle, steering) in [-1, 1]. ``info`` holds the distance to the target (m),
    whether it is captured, and the step's obstacle, wall and target contacts.
    """

    metadata = {"render_modes": ["rgb_array", "human"] if _DISPLAY else ["rgb_array"], "render_fps": 10}

    def __init__(self, scene="scene1", start=None, tracking_steps=None, env_index=0, render_mode=None):
        if render_mode not in (None, *self.metadata["render_modes"]):
            why = "" if _DISPLAY or render_mode != "human" else " ('human' needs a display: DISPLAY is not set)"
            raise ValueError(f"render_mode {render_mode!r}: one of {self.metadata['render_modes']} or None{why}")
        self._env = _native.AuvEnv(str(scene), start, tracking_steps)
        self._seeds = _Seeded(env_index)
        self.observation_space, self.action_space = _auv_spaces()
        self.observation_names = [name for name, _, _ in _native.observation_layout()]
        self.action_names = list(_native.ACTION_NAMES)
        self.render_mode = render_mode
        self.max_steps = self._env.max_steps
        self._figure = None

    @property
    def scene_name(self) -> str:
        return self._env.scene_name

    @property
    def config_hash(self) -> int:
        """The scene's config hash, as demonstration files record it."""
        return self._env.config_hash

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        s = self._seeds.next(seed, self.np_random)
        obs = self._env.reset(s)
        return obs, {"episode_seed": s}

    def step(self, action):
        obs, reward, terminated, truncated, info = self._env.step(_action(action, self.action_space.shape))
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the environment with render_mode='rgb_array'")
            return None
        frame = top_view(self._env.render_state())
        if self.render_mode == "rgb_array":
            return frame
        return self._show(frame)

    def _show(self, frame):
        try:
            import matplotlib.pyplot as plt
        except ImportError as e:
            raise gymnasium.error.DependencyNotInstalled("render_mode='human' needs matplotlib") from e
        if self._figure is None:
            plt.ion()
            self._figure = plt.imshow(frame)
            plt.axis("off")
        else:
            self._figure.set_data(frame)
        plt.pause(1.0 / self.metadata["render_fps"])
        return None

    def close(self):
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure.figure)
            self._figure = None


class PendulumEnv(gymnasium.Env):
    """mag's copy of Gymnasium's Pendulum-v1, in Gymnasium's units (torque in [-2, 2] N m).

    ``set_state(theta, theta_dot)`` starts it where another implementation starts.
    """

    metadata = {"render_modes": []}

    def __init__(self, scene="pendulum", env_index=0):
        self._env = _native.PendulumEnv(str(scene))
        self._seeds = _Seeded(env_index)
        self.max_torque = self._env.max_torque
        high = np.array([1.0, 1.0, self._env.max_speed], dtype=np.float32)
        self.observation_space = spaces.Box(low=-high, high=high, dtype=np.float32)
        self.action_space = spaces.Box(low=-self.max_torque, high=self.max_torque, shape=(1,), dtype=np.float32)
        self.max_steps = self._env.max_steps

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        s = self._seeds.next(seed, self.np_random)
        return self._env.reset(s), {"episode_seed": s}

    def set_state(self, theta: float, theta_dot: float) -> np.ndarray:
        return self._env.set_state(float(theta), float(theta_dot))

    def step(self, action):
        torque = _action(action, self.action_space.shape)
        obs, reward, terminated, truncated = self._env.step(torque / np.float32(self.max_torque))
        return obs, float(reward), terminated, truncated, {}


class VectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` environments of one scene stepped together in Rust (the interpreter's lock is
    released while they step), with Gymnasium's same-step autoreset: where an episode ends the
    returned observation is the next episode's first, and ``info["final_obs"]`` (rows selected
    by ``info["_final_obs"]``) holds the last one. ``scene`` may be ``pendulum``; the other
    arguments are ``AuvTrackingEnv``'s. Environment ``k`` runs the episodes of an
    ``AuvTrackingEnv`` with ``env_index=k`` and the same seed.
    """

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs=1, scene="scene1", start=None, tracking_steps=None):
        self._v = _native.VecEnv(str(scene), int(num_envs), start, tracking_steps)
        self.num_envs = self._v.num_envs
        if self._v.act_dim == 1:
            single = PendulumEnv(str(scene))
            self.single_observation_space, self.single_action_space = single.observation_space, single.action_space
            self._scale = np.float32(single.max_torque)
        else:
            self.single_observation_space, self.single_action_space = _auv_spaces()
            self._scale = np.float32(1.0)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._np_random = None

    def reset(self, *, seed=None, options=None):
        if isinstance(seed, (list, tuple)):
            raise ValueError("VectorEnv.reset takes one seed for all its environments (environment k runs episode seeds of index k)")
        if seed is None:
            if self._np_random is None:
                self._np_random, _ = gymnasium.utils.seeding.np_random()
            seed = int(self._np_random.integers(0, _SEED_RANGE))
        return self._v.reset(int(seed)), {}

    def step(self, actions):
        a = _action(actions, self.action_space.shape)
        obs, rewards, terminated, truncated, final_obs, distance = self._v.step(a / self._scale)
        ended = terminated | truncated
        info = {"distance": distance, "_distance": np.ones(self.num_envs, dtype=bool)}
        if ended.any():
            info["final_obs"] = final_obs
            info["_final_obs"] = ended
        return obs, rewards.astype(np.float64), terminated, truncated, info


class Expert:
    """The expert that demonstrates a scene, as a callable: ``action = expert(obs)``. Call
    ``reset()`` at every episode start (it estimates the current from the episode so far)."""

    def __init__(self, scene="scene1"):
        self._expert = _native.Expert(str(scene))

    def reset(self):
        self._expert.reset()

    def __call__(self, obs) -> np.ndarray:
        return self._expert.act(np.ascontiguousarray(obs, dtype=np.float32))
