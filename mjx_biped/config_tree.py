"""Nested frozen config dataclasses, addressed by dotted paths.

A config is a frozen dataclass whose fields are values or further frozen dataclasses (groups, as MuJoCo
Playground groups ``reward_config``). A *path* names one leaf: ``"reward.speed_weight"``, or ``"ctrl_dt_s"`` for a
top-level field. Overrides are ``{path: value}``; a group's name may also be given a dict of its own fields
(``{"reward": {"speed_weight": 1.0}}``), and a config class may accept other spellings through a class attribute
``ALIASES`` (name -> path): the biped's accepts the names of its flat layout from before the groups, so that
configs saved with them still load.

Building from overrides (``build``) lets the top-level ``__post_init__`` fill fields derived from others (a
preset's values); ``replace`` changes a built config and re-validates it, derived fields staying as they are;
``with_values`` sets (possibly traced) arrays without validating (a population member inside a shared program).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any


def _is_group(value) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def _group_default(f: dataclasses.Field):
    if f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        value = f.default
    return value if _is_group(value) else None


def paths(cls) -> tuple[str, ...]:
    """Every leaf path of config class ``cls`` (groups are found from their default values)."""
    out = []
    for f in dataclasses.fields(cls):
        group = _group_default(f)
        out += [f"{f.name}.{p}" for p in paths(type(group))] if group is not None else [f.name]
    return tuple(out)


def flatten(config) -> dict[str, Any]:
    """``{path: value}`` of every leaf of a config instance."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if _is_group(value):
            out.update({f"{f.name}.{p}": v for p, v in flatten(value).items()})
        else:
            out[f.name] = value
    return out


def get(config, path: str):
    for name in path.split("."):
        config = getattr(config, name)
    return config


def canonical(cls, overrides: dict | None) -> dict[str, Any]:
    """``overrides`` with every key a leaf path of ``cls``: group dicts expanded, ``cls.ALIASES`` spellings
    renamed. A key that is neither raises a ValueError naming it and the paths there are."""
    known = set(paths(cls))
    groups = {p.split(".")[0] for p in known if "." in p}
    aliases = getattr(cls, "ALIASES", {})
    out: dict[str, Any] = {}
    for key, value in (overrides or {}).items():
        if key in groups and isinstance(value, dict):
            items = {f"{key}.{k}": v for k, v in value.items()}
        else:
            items = {aliases.get(key, key): value}
        for path, v in items.items():
            if path not in known:
                raise ValueError(f"{cls.__name__} has no field {path!r}; its fields: {sorted(known)}"
                                 + (f" (or a name of {cls.__name__}.ALIASES)" if aliases else ""))
            out[path] = v
    return out


def _split(updates: dict[str, Any]) -> tuple[dict, dict]:
    """``{path: value}`` -> (top-level fields, {group: {sub-path: value}})."""
    top, sub = {}, {}
    for path, v in updates.items():
        head, _, rest = path.partition(".")
        if rest:
            sub.setdefault(head, {})[rest] = v
        else:
            top[path] = v
    return top, sub


def build(cls, overrides: dict | None = None):
    """A new ``cls`` from its defaults and ``overrides`` (any spelling ``canonical`` accepts). The groups are
    built first and the top level last, so its ``__post_init__`` fills and validates everything."""
    top, sub = _split(canonical(cls, overrides))
    for f in dataclasses.fields(cls):
        if f.name in sub:
            top[f.name] = build(type(_group_default(f)), sub[f.name])
    return cls(**top)


def replace(config, overrides: dict | None = None):
    """``config`` with ``overrides`` (any spelling ``canonical`` accepts) replaced and validated again (the top
    level's ``__post_init__``); fields it derived from others keep their values."""
    if not overrides:
        return config
    top, sub = _split(canonical(type(config), overrides))
    for name, group_updates in sub.items():
        top[name] = replace(getattr(config, name), group_updates)
    return dataclasses.replace(config, **top)


def with_values(config, values: dict[str, Any]):
    """A copy of ``config`` whose leaves at the paths in ``values`` hold the given (possibly traced) arrays.

    Validation is bypassed on purpose: each value was validated when its own config was built; the copy only
    exists while a program shared by several configs (a population's members) is traced."""
    new = copy.copy(config)
    top, sub = _split(values)
    for name, v in top.items():
        if not hasattr(config, name) or _is_group(getattr(config, name)):
            raise ValueError(f"{type(config).__name__} has no value field {name!r}")
        object.__setattr__(new, name, v)
    for name, group_values in sub.items():
        if not _is_group(getattr(config, name, None)):
            raise ValueError(f"{type(config).__name__} has no group {name!r}")
        object.__setattr__(new, name, with_values(getattr(config, name), group_values))
    return new
