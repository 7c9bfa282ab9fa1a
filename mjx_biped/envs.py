"""Environments the way MuJoCo Playground and Brax users load and train them.

    from mjx_biped import envs
    cfg = envs.default_config("BipedWalk")                      # an EnvConfig (frozen dataclass)
    env = envs.load("BipedWalk", config_overrides={"terrain": "noisy"})

Every registered environment (``mjx_biped.registry``: ``BipedWalk``, ``BipedWalkNoisy``, ``ToyCartPendulum``)
is a Brax ``Env`` (``reset(rng)``, ``step(state, action)``, unbatched) that works unchanged inside Brax's
training wrappers (``brax.envs.training.wrap``: Vmap, Episode and AutoReset wrappers) and with
``brax.training.agents.ppo.train``; ``brax_ppo_shim`` supplies the one function current JAX lacks there.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np
from mjx_biped import _quiet_warp  # noqa: F401  (before a user's brax / mujoco.mjx import: silences Warp's probe)

from mjx_biped.registry import (Entry, canonical_name, config_class, default_config, episode_steps, load,  # noqa: F401
                                make_config, member_fields, names, register)


# ------------------------------------------------------------------------------------------- Brax's trainers
def _device_put_replicated(x, devices):
    """What ``jax.device_put_replicated`` did: every leaf of ``x`` stacked once per device along a new leading
    axis, that axis sharded over ``devices`` (the layout ``jax.pmap`` expects)."""
    devices = list(devices)
    mesh = jax.sharding.Mesh(np.array(devices), ("devices",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("devices"))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x)


@contextlib.contextmanager
def brax_ppo_shim():
    """While open, ``jax.device_put_replicated`` exists again (JAX removed it; brax 0.14's ``ppo.train``,
    ``sac.train`` and ``apg.train`` call it once to place the training state on the devices). Nothing else of
    Brax or JAX is changed; on a JAX that still has the function this does nothing.

        with envs.brax_ppo_shim():
            make_policy, params, metrics = ppo.train(environment=envs.load("BipedWalk"), ...)
    """
    try:
        jax.device_put_replicated  # noqa: B018  (present: nothing to do)
        present = True
    except AttributeError:
        present = False
    if present:
        yield
        return
    jax.device_put_replicated = _device_put_replicated
    try:
        yield
    finally:
        del jax.device_put_replicated
