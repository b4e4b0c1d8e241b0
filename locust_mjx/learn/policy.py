"""Exported policies: the actor, its observation normaliser and its network config.

A policy directory holds ``policy.json`` (format, network shapes, the env config it was trained
with) and ``policy.msgpack`` (actor parameters and normaliser). Loading needs only this module
and :mod:`locust_mjx.learn.networks`: no training code.

Format versions (``policy.json``'s ``format``): 1, the only one so far, is every policy shipped
in results/. Its env config holds the fields of the locust-mjx that wrote it: a field added
later takes its default, the behaviour from before the field existed (no hold, the nominal
physics, a target in the world frame). A change of the files, or of the observation or action
layout (docs/env.md), is a new version, and version 1 is then read here, in one place.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from locust_mjx.core.serialize import Format, read_format_json
from locust_mjx.learn.networks import Actor, NetworkConfig, deterministic_action

FORMAT = Format("locust-mjx-policy", 1)
JSON_NAME, PARAMS_NAME = "policy.json", "policy.msgpack"


class PolicyError(ValueError):
    """A policy directory that cannot be loaded; the message says why."""


def export_policy(directory: Path, actor_params, normalizer, net: NetworkConfig,
                  env_config: dict, selected: dict | None = None) -> Path:
    """Write the policy; ``selected`` (kept in ``policy.json``) says why this one was chosen."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    payload = {"actor": actor_params, "obs_mean": normalizer.mean, "obs_var": normalizer.var}
    (directory / PARAMS_NAME).write_bytes(serialization.to_bytes(jax.device_get(payload)))
    meta = {"format": FORMAT.tag, "network": net.to_json(), "env": env_config}
    if selected is not None:
        meta["selected"] = selected
    (directory / JSON_NAME).write_text(json.dumps(meta, indent=2))
    return directory


class Policy:
    """Deterministic actions (tanh of the mean) from raw observations."""

    def __init__(self, directory: Path):
        directory = Path(directory)
        if (directory / "policy").is_dir() and not (directory / JSON_NAME).exists():
            directory = directory / "policy"  # a run directory: use its exported policy
        meta_path, params_path = directory / JSON_NAME, directory / PARAMS_NAME
        meta, self.version = read_format_json(
            meta_path, params_path, FORMAT, PolicyError,
            f"{directory} is not an exported policy or a run directory with one")
        self.directory = directory
        self.meta, self.net = meta, NetworkConfig.from_json(meta["network"])
        self.actor = Actor(self.net.actor_hidden, self.net.action_size)
        template = {"actor": self.actor.init(jax.random.PRNGKey(0), jnp.zeros((1, self.net.obs_size))),
                    "obs_mean": np.zeros(self.net.obs_size, np.float32),
                    "obs_var": np.zeros(self.net.obs_size, np.float32)}
        try:
            params = serialization.from_bytes(template, params_path.read_bytes())
        except Exception as err:  # msgpack or shape errors: name the file
            raise PolicyError(f"{params_path} is corrupt or does not match {meta_path}: {err}") from err
        self.params = params
        self._act = jax.jit(self.apply)

    @property
    def env_config(self) -> dict:
        return self.meta["env"]

    def apply(self, params, obs):
        """Actions from raw observations: a pure function of the parameters, to jit or vmap."""
        norm = jnp.clip((obs - params["obs_mean"]) / jnp.sqrt(params["obs_var"] + 1e-6), -10, 10)
        return deterministic_action(self.actor, params["actor"], norm)

    def __call__(self, obs) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.shape[-1] != self.net.obs_size:
            raise PolicyError(f"observation of size {obs.shape[-1]} given to a policy trained on "
                              f"size {self.net.obs_size}")
        return np.asarray(self._act(self.params, obs))
