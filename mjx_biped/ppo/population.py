"""Populations: several training runs ("members") trained as one program.

A member is a ``TrainConfig``: its configuration name, environment overrides and seed. Members that differ only
in their seed and in the environment's member-data fields (``MEMBER_DATA_FIELDS`` of the environment's config:
reward weights, the imitation-decay alpha, RSI and its window, the imitation-reward and reference switches) form
one *group*: one compiled program, the fields that differ passed to it as per-member arrays (``member_values``).
So config1, decay025, decay05, norsi and ppo_baseline, at any seeds, are one group. Members that differ in
anything else (the network, the torso actuation, PPO sizes or hyper-parameters) are different programs
(``groups``), trained one after the other in the same process.

Layout: member ``name`` / ``seed k`` writes a single run's directory, ``RUN_DIR/<name>/seed<k>``;
``RUN_DIR/population.json`` lists every member of the run directory (all groups). A member whose loss or
parameters became non-finite is stopped alone (the trainer keeps its last finite state, saves it and writes
``stopped.json`` in its directory); a resumed population leaves it out.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from mjx_biped import config_tree, registry
from mjx_biped.ppo import configs
from mjx_biped.ppo.configs import ConfigError, TrainConfig

POPULATION_FILE = "population.json"
STOPPED_FILE = "stopped.json"


def env_config(cfg: TrainConfig):
    try:
        return registry.make_config(cfg.env, config_overrides=cfg.env_overrides)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{member_name(cfg)}: environment config: {e}") from e


def member_name(cfg: TrainConfig) -> str:
    return f"{cfg.name}/seed{cfg.seed}"


def member_dir(run_dir, cfg: TrainConfig) -> Path:
    return Path(run_dir) / configs.dir_name(cfg.name) / f"seed{cfg.seed}"


def static_env(env_cfg, data_fields) -> dict:
    """An environment config's leaves (``{path: value}``) but its member-data fields: what must be equal to
    share a program."""
    return {k: v for k, v in config_tree.flatten(env_cfg).items() if k not in data_fields}


def static_part(cfg: TrainConfig) -> str:
    """What the members of one program must share, as a canonical string: the whole TrainConfig but its name,
    seed and the environment's member-data fields."""
    data_fields = registry.member_fields(cfg.env)
    env = static_env(env_config(cfg), data_fields)
    rest = dataclasses.replace(cfg, name="", seed=0, env_overrides={}).to_dict()
    return json.dumps([env, rest], sort_keys=True, default=str)


def groups(cfgs) -> list[list[TrainConfig]]:
    """The members split into programs (first appearance order); each list is one group."""
    out: dict[str, list] = {}
    for c in cfgs:
        out.setdefault(static_part(c), []).append(c)
    return list(out.values())


def check_members(cfgs) -> None:
    """Raise ConfigError unless the members are distinct and form one group."""
    names = [member_name(c) for c in cfgs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"population members repeat: {dup}")
    if len({c.env for c in cfgs}) > 1:
        raise ConfigError(f"population members use different environments: {sorted({c.env for c in cfgs})}")
    parts = [static_part(c) for c in cfgs]
    for c, s in zip(cfgs[1:], parts[1:]):
        if s != parts[0]:
            a, b = (json.loads(x) for x in (parts[0], s))
            diff = sorted({k for k in set(a[0]) | set(b[0]) if a[0].get(k) != b[0].get(k)}
                          | {k for k in set(a[1]) | set(b[1]) if a[1].get(k) != b[1].get(k)})
            raise ConfigError(f"members {member_name(cfgs[0])} and {member_name(c)} differ in {diff}, which are "
                              f"not member data: they need separate programs (population.groups)")


def differing_fields(env_cfgs, fields) -> tuple[str, ...]:
    """Those of ``fields`` whose values differ between these environment configs."""
    first = env_cfgs[0]
    return tuple(f for f in fields
                 if any(np.any(np.asarray(config_tree.get(e, f)) != np.asarray(config_tree.get(first, f)))
                        for e in env_cfgs[1:]))


def stacked_values(env_cfgs, fields) -> dict[str, np.ndarray]:
    """``fields`` of each environment config, stacked on a leading axis (float32, or bool for switches)."""
    out = {}
    for f in fields:
        v = np.stack([np.asarray(config_tree.get(e, f)) for e in env_cfgs])
        out[f] = v if v.dtype == bool else v.astype(np.float32)
    return out


def varying_fields(cfgs) -> tuple[str, ...]:
    """The member-data fields whose values differ between the members (the program's per-member inputs)."""
    data_fields = registry.member_fields(cfgs[0].env)
    return differing_fields([env_config(c) for c in cfgs], data_fields)


def member_values(cfgs, fields) -> dict[str, np.ndarray]:
    """``fields`` of every member's environment config, stacked on a leading member axis."""
    return stacked_values([env_config(c) for c in cfgs], fields)


# ------------------------------------------------------------------------------------------- the directory
def record(run_dir, cfgs) -> None:
    """Add the members to ``run_dir/population.json`` (kept: members already listed)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / POPULATION_FILE
    entries = json.loads(path.read_text())["members"] if path.is_file() else []
    known = {(e["name"], e["seed"]) for e in entries}
    entries += [{"name": c.name, "seed": int(c.seed), "dir": str(member_dir(Path("."), c))}
                for c in cfgs if (c.name, int(c.seed)) not in known]
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"members": entries}, indent=1))
    tmp.replace(path)


def read(run_dir) -> list[Path] | None:
    """The member directories of the population at ``run_dir``, or None for a single run."""
    path = Path(run_dir) / POPULATION_FILE
    if not path.is_file():
        return None
    return [Path(run_dir) / e["dir"] for e in json.loads(path.read_text())["members"]]


def is_stopped(member_run_dir) -> bool:
    return (Path(member_run_dir) / STOPPED_FILE).is_file()


def mark_stopped(member_run_dir, update: int, reason: str) -> None:
    Path(member_run_dir).mkdir(parents=True, exist_ok=True)
    (Path(member_run_dir) / STOPPED_FILE).write_text(json.dumps({"update": int(update), "reason": reason}))
