"""``VectorEnv`` as a Stable-Baselines3 ``VecEnv``: SB3's algorithms step mag's environments in
Rust, with SB3's own conventions (same-step autoreset, ``terminal_observation`` and
``TimeLimit.truncated`` in each environment's info). Needs ``stable-baselines3``."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .envs import VectorEnv


class Sb3VecEnv(VecEnv):
    """``num_envs`` environments of ``scene`` (see ``VectorEnv``) for Stable-Baselines3."""

    def __init__(self, num_envs=8, scene="scene1", start=None, tracking_steps=None):
        self._v = VectorEnv(num_envs, scene=scene, start=start, tracking_steps=tracking_steps)
        super().__init__(self._v.num_envs, self._v.single_observation_space, self._v.single_action_space)
        self._actions = None

    def reset(self):
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        obs, _ = self._v.reset(seed=seed)
        self._reset_seeds()
        return obs

    def step_async(self, actions):
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self._v.action_space.shape)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self._v.step(self._actions)
        dones = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos[i]["captured"] = bool(terminated[i] and rewards[i] > 0)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self._v, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        raise AttributeError(f"Sb3VecEnv environments have no settable attribute {attr_name!r}")

    def env_method(self, method_name, *args, indices=None, **kwargs):
        raise AttributeError(f"Sb3VecEnv environments have no method {method_name!r} to call one by one")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]
