"""The environment registry (name -> config class, environment class, defaults), in MuJoCo Playground's
conventions. Pure Python: classes are named as ``"module:attribute"`` and imported when first used, so that
configs can check an environment name without importing any physics. Users go through ``mjx_biped.envs``.

Names: ``BipedWalk`` (the paper's walking task: flat ground and ramps, the shipped gait generator's reference),
``BipedWalkNoisy`` (the same on the noisy planes NP0 / NP1), ``ToyCartPendulum`` (a small pure-JAX stand-in with
the biped's interface, for testing and benchmarking the trainer; nothing trained on it is shipped). Training
configs name them by their short names (``TrainConfig.env``): ``biped`` and ``toy``.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable, NamedTuple, Optional

from mjx_biped import config_tree


class Entry(NamedTuple):
    """How to build one environment: ``config_class`` and ``env_class`` as ``"module:attribute"`` (imported
    when first used, so that listing names imports no physics), ``defaults`` the config paths this name sets
    on top of the config class's own defaults, ``member_fields`` the config paths that may differ between the
    members of one training program (``mjx_biped.ppo.population``), ``episode_steps`` the config's episode
    length in control steps."""
    config_class: str
    env_class: str
    defaults: dict
    member_fields: str
    episode_steps: Callable[[Any], int]


_ENVIRONMENTS: dict[str, Entry] = {}
_SHORT_NAMES: dict[str, str] = {}


def register(name: str, entry: Entry, short_name: Optional[str] = None) -> None:
    """Add an environment under ``name`` (and ``short_name``, the spelling training configs store)."""
    _ENVIRONMENTS[name] = entry
    if short_name is not None:
        _SHORT_NAMES[short_name] = name


def names() -> tuple[str, ...]:
    return tuple(_ENVIRONMENTS)


def canonical_name(name: str) -> str:
    """``name`` or a training config's short name (``biped``, ``toy``) -> the registered name; an unknown name
    raises a ValueError that lists the known ones."""
    full = _SHORT_NAMES.get(name, name)
    if full not in _ENVIRONMENTS:
        known = ", ".join(list(_ENVIRONMENTS) + list(_SHORT_NAMES))
        raise ValueError(f"unknown environment {name!r}; known: {known}")
    return full


def _resolve(path: str):
    module, attr = path.split(":")
    return getattr(importlib.import_module(module), attr)


def entry(name: str) -> Entry:
    return _ENVIRONMENTS[canonical_name(name)]


def config_class(name: str) -> type:
    return _resolve(entry(name).config_class)


def member_fields(name: str) -> tuple[str, ...]:
    """The config fields that may differ between the members of one training program (see ``Entry``)."""
    return tuple(_resolve(entry(name).member_fields))


def default_config(name: str = "BipedWalk"):
    """The environment's default config (a frozen dataclass; ``load``'s ``config_overrides`` or
    ``make_config`` change it)."""
    return make_config(name)


def make_config(name: str, config=None, config_overrides: Optional[dict] = None):
    """The config of environment ``name``. ``config_overrides``: ``{path: value}`` as ``mjx_biped.config_tree``
    reads it (``"reward.speed_weight"``, a group's dict, or a name of the config's older flat layout). Without
    ``config``, built from the name's defaults and the overrides together (so that fields derived from others,
    such as the reward preset's values or the terrain's default ramps, follow the overrides); with ``config``,
    that config with the overrides replaced (its derived fields stay). A field the config does not have raises
    a ValueError naming it and the fields there are."""
    e = entry(name)
    cls = _resolve(e.config_class) if config is None else type(config)
    try:
        overrides = config_tree.canonical(cls, config_overrides)
    except ValueError as err:
        raise ValueError(f"config_overrides of {canonical_name(name)}: {err}") from None
    if config is None:
        return config_tree.build(cls, {**config_tree.canonical(cls, e.defaults), **overrides})
    return config_tree.replace(config, overrides)


def canonical_overrides(name: str, overrides: Optional[dict]) -> dict:
    """``overrides`` of environment ``name`` with every key a path of its config (``config_tree.canonical``);
    a key the config does not have is kept as it is (``make_config`` names it)."""
    cls = config_class(name)
    out = {}
    for key, value in (overrides or {}).items():
        try:
            out.update(config_tree.canonical(cls, {key: value}))
        except ValueError:
            out[key] = value
    return out


def load(name: str = "BipedWalk", config=None, config_overrides: Optional[dict] = None, **env_kwargs):
    """The registered environment ``name`` built from ``make_config(name, config, config_overrides)``;
    ``env_kwargs`` go to the environment's constructor (the biped takes ``generator=`` for another gait
    generator)."""
    cfg = make_config(name, config, config_overrides)
    return _resolve(entry(name).env_class)(cfg, **env_kwargs)


def episode_steps(name: str, config) -> int:
    """The episode length, in control steps, of an environment built from ``config``."""
    return int(entry(name).episode_steps(config))


register("BipedWalk", Entry("mjx_biped.env.config:EnvConfig", "mjx_biped.env.biped:BipedEnv", {},
                            "mjx_biped.env.config:MEMBER_DATA_FIELDS", lambda c: c.episode_steps),
         short_name="biped")
register("BipedWalkNoisy", Entry("mjx_biped.env.config:EnvConfig", "mjx_biped.env.biped:BipedEnv",
                                 {"terrain.kind": "noisy"}, "mjx_biped.env.config:MEMBER_DATA_FIELDS",
                                 lambda c: c.episode_steps))
register("ToyCartPendulum", Entry("mjx_biped.ppo.toy_env:ToyEnvConfig", "mjx_biped.ppo.toy_env:ToyEnv", {},
                                  "mjx_biped.ppo.toy_env:MEMBER_DATA_FIELDS", lambda c: c.episode_length),
         short_name="toy")


