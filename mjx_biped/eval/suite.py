"""Run the demos for one or several policies and store the results (what ``eval.py`` calls).

For each policy: its training environment config (``env_overrides`` of its checkpoint) with the evaluation's
terrain, commands and durations replacing the training distributions; one environment per terrain kind
("plane": flat and ramps, with the tracking demo's command knots; "noisy": the per-sphere-plane noisy
ground) and one compiled ``Rollout`` per (environment, network architecture).

Pools (``plan``): each demo runs as one pool of slots on its terrain's environment, except for the Table-1
demos - velocity, rotation, noisy - under ``merge_table``: "all" (the GPU default) runs the three as ONE pool on
the noisy environment, their flat and ramp trials being zero-amplitude profiles with the ramp
added (``BipedEnv.contact_profile``: the same ground as the plane environment, up to float32 round-off);
"terrain" runs the Table-1 demos of one terrain as one pool (velocity + rotation on the plane environment,
noisy alone); "off": one pool per demo. A GPU control step costs a fixed part plus little per environment, so
a pool costs about what its longest demo does alone, where separate pools pay the fixed part once each
(measurements: ``docs/performance.md``). Pools on one environment are padded to shared batch sizes
(``batch_sizes``) so they share compilations; with ``shrink`` (the GPU default) a pool shrinks as its trials
finish (``Rollout.run_many``, one compilation per size).

Outputs under ``out/<policy slug>/``: ``<demo>.npz`` (the summary arrays) and ``results.json`` (scalars,
timings per pool, the policy's source and config, the environment configs used), written after every pool
with ``"partial": true`` until the evaluation ends: an evaluation stopped part-way keeps the pools it finished.
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from pathlib import Path

import numpy as np

from mjx_biped.eval import demos as demos_lib
from mjx_biped.eval.rollout import Rollout, SEGMENT_STEPS


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    demos: tuple = demos_lib.DEMOS
    quick: bool = False
    trials: int | None = None
    seed: int = 0
    max_batch: int | None = None          # split a demo into chunks of at most this many trials
    segment_steps: int = SEGMENT_STEPS
    progress: bool = True
    early_stop: bool = True               # a finished trial frees its slot (benchmarks of the worst case: False)
    share_batch: bool = True              # pad the demos of one environment to one batch size (one compilation)
    noisy_contact: str = "planes"         # contact model of the noisy planes (EnvConfig.terrain.noisy_contact)
    merge_table: str | None = None        # Table-1 pools, one of MERGES (None: "all" on a GPU, else "off")
    shrink: bool | None = None            # shrink a pool as its trials finish (None: on a GPU, not on a CPU)
    solver_loop: str = "while"            # MJX's solver loop (EnvConfig.solver.loop; "fixed": no GPU predicate reads)
    cholesky: str | None = None           # MJX's Cholesky solves (EnvConfig.solver.cholesky; None: "unrolled" on a GPU)
    linesearch: str = "scan"              # MJX's line-search loop (EnvConfig.solver.linesearch; "while": stops early)
    # ((EnvConfig path, value), ...) applied over every policy's training environment (``env_config_for``): an
    # evaluation under another rule, e.g. the authors' code's termination band; () = the training environment
    env_overrides: tuple = ()

    def to_dict(self):
        return dataclasses.asdict(self)

    def solver_options(self) -> dict:
        """The EnvConfig paths of MJX's solver that the evaluation sets (``mjx_biped.mjx_solver``)."""
        return {"solver.loop": self.solver_loop, "solver.cholesky": self.cholesky, "solver.linesearch": self.linesearch}

    def resolved(self, backend: str | None = None) -> "EvalConfig":
        """This config with the GPU-dependent choices decided: ``merge_table`` None -> "all" on a GPU
        backend ("terrain" with the height-field contact, which cannot hold ramps), else "off"; ``shrink``
        None -> True on a GPU backend (a small batch's step costs about half a large one's there, so gathering
        the running trials into smaller batches pays), else False (on a CPU each batch size costs a
        compilation of tens of seconds, more than the short ``--quick`` grid's idle slots); ``cholesky`` None
        -> "unrolled" on a GPU backend (cheaper steps, the same results up to float32 rounding), else MJX's
        "xla". The GPU choices are the fastest measured for the Table-1 grid (docs/performance.md).
        ``max_batch`` None -> no cap on a GPU, ``CPU_MAX_BATCH`` on a CPU (see there)."""
        if backend is None:
            import jax
            backend = jax.default_backend()
        gpu = backend == "gpu"
        if self.merge_table is not None and self.merge_table not in MERGES:
            raise ValueError(f"merge_table={self.merge_table!r}: expected one of {MERGES} or None (auto)")
        merge = ("all" if gpu else "off") if self.merge_table is None else self.merge_table
        if merge == "all" and self.noisy_contact != "planes":
            if self.merge_table:
                raise ValueError(f"merge_table='all' needs noisy_contact='planes' (ramps on the noisy ground), "
                                 f"got {self.noisy_contact!r}")
            merge = "terrain"
        cholesky = ("unrolled" if gpu else "xla") if self.cholesky is None else self.cholesky
        shrink = gpu if self.shrink is None else bool(self.shrink)
        max_batch = self.max_batch if self.max_batch is not None or gpu else CPU_MAX_BATCH
        return dataclasses.replace(self, merge_table=merge, cholesky=cholesky, shrink=shrink, max_batch=max_batch)


MERGES = ("off", "all", "terrain")      # EvalConfig.merge_table; see the module doc
# CPU pools are capped: large ones have hung in XLA CPU (the first segment's output never ready) where pools of
# this size have not (docs/performance.md), and a CPU step costs in proportion to the batch anyway.
CPU_MAX_BATCH = 310


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "policy"


def unique_labels(labels) -> list[str]:
    """``labels`` with the k-th repeat of a label named ``label #k`` (k >= 2): table rows and output folders
    need one name per policy."""
    seen, out = {}, []
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        out.append(label if seen[label] == 1 else f"{label} #{seen[label]}")
    return out


# EnvConfig paths the evaluation sets itself (ground, durations, command knots; the solver through its own flags):
# an evaluation override of one of them is refused (``eval_overrides``).
EVAL_OWNED_PATHS = ("terrain.kind", "terrain.ramp_range_deg", "terrain.rough_fraction", "terrain.noisy_contact",
                    "episode_length_s", "command.knots", "command.knot_dt_s")


def eval_overrides(items) -> tuple:
    """``EvalConfig.env_overrides`` from ``{path: value}`` or ``[(path, value), ...]``: paths made canonical
    (any spelling ``EnvConfig`` accepts), lists made tuples; a path the evaluation sets itself
    (``EVAL_OWNED_PATHS``, ``solver.*``) or one ``EnvConfig`` does not have is a ValueError naming it."""
    from mjx_biped import config_tree
    from mjx_biped.env.config import EnvConfig
    items = dict(items or {})
    try:
        over = config_tree.canonical(EnvConfig, items)
    except (TypeError, ValueError, KeyError) as e:
        raise ValueError(f"evaluation env override {items}: {e}") from e
    owned = sorted(k for k in over if k in EVAL_OWNED_PATHS or k.startswith("solver."))
    if owned:
        raise ValueError(f"evaluation env override of {owned}: the evaluation sets these itself (its demos' ground, "
                         f"durations and commands; the solver through --solver-loop, --cholesky, --linesearch); "
                         f"expected other EnvConfig paths, e.g. reward.terminate_height_range_m")
    freeze = lambda v: tuple(freeze(x) for x in v) if isinstance(v, (list, tuple)) else v
    return tuple((k, freeze(v)) for k, v in sorted(over.items()))


def override_tag(env_overrides) -> str:
    """The text that marks the labels and groups of an evaluation under ``EvalConfig.env_overrides``
    ("" when there are none), so its results never stand in for those of the training environment."""
    if not env_overrides:
        return ""
    fmt = lambda v: "[" + ",".join(fmt(x) for x in v) + "]" if isinstance(v, tuple) else f"{v}"
    return " [eval " + ", ".join(f"{k}={fmt(v)}" for k, v in env_overrides) + "]"


def env_config_for(policy, terrain: str, on, noisy_contact: str = "planes", solver: dict | None = None,
                   overrides: tuple = ()):
    """The evaluation environment of ``terrain`` for ``policy``, long enough and with enough command knots
    for every demo in ``on`` (the demos that run on it); ``solver``: EnvConfig paths of MJX's solver
    (``EvalConfig.solver_options``), MJX's own where absent; ``overrides``: ``EvalConfig.env_overrides``,
    applied over the policy's training overrides."""
    from mjx_biped import config_tree
    from mjx_biped.env.config import EnvConfig
    knots = 1
    for d in on:
        if d.profile_mps is not None:
            knots = max(knots, len(d.profile_mps))
    extra = dict(eval_overrides(overrides))
    try:
        over = config_tree.canonical(EnvConfig, policy.env_overrides)
        over.update(extra)
        over.update({"terrain.kind": terrain, "terrain.ramp_range_deg": (0.0, 0.0), "terrain.rough_fraction": 0.0,
                     "episode_length_s": max(d.duration_s for d in on), "command.knots": knots,
                     "command.knot_dt_s": demos_lib.TRACKING_KNOT_DT_S, **(solver or {})})
        if terrain == "noisy":
            over["terrain.noisy_contact"] = noisy_contact
        return EnvConfig.build(over)
    except (TypeError, ValueError) as e:
        with_eval = f" with the evaluation's env overrides {extra}" if extra else ""
        raise ValueError(f"policy {policy.label!r}: its training env_overrides {policy.env_overrides}{with_eval} do "
                         f"not fit this EnvConfig: {e}") from e


def demo_env_config(policy, demo_name: str):
    """The evaluation environment of one full-size demo (e.g. "noisy") for ``policy``, as ``env_config_for``
    builds it for that demo alone: for tools that run the demo's ground outside the suite."""
    demo = [d for d in demos_lib.make_demos((demo_name,)) if d.name == demo_name]
    return env_config_for(policy, demo[0].terrain, demo)


def plan(demo_list, merge_table: str = "off") -> list[tuple[str, tuple]]:
    """The pools of a run, in demo order: ``[(environment terrain, (demo, ...)), ...]``. Every demo is its own
    pool on its terrain's environment, except that ``merge_table`` (one of ``MERGES``) "all" puts the Table-1
    demos (when at least two are asked for) into one pool on the noisy environment, and "terrain" the Table-1
    demos of each terrain into one pool on that terrain's environment."""
    if merge_table not in MERGES:
        raise ValueError(f"merge_table={merge_table!r}: expected one of {MERGES}")
    table = [d for d in demo_list if d.name in demos_lib.TABLE_DEMOS]
    groups = []                                          # (terrain, demos) of each merged pool
    if merge_table == "all":
        groups = [("noisy", tuple(table))]
    elif merge_table == "terrain":
        groups = [(t, tuple(d for d in table if d.terrain == t)) for t in dict.fromkeys(d.terrain for d in table)]
    groups = [(t, g) for t, g in groups if len(g) >= 2]
    pools = []
    for d in demo_list:
        group = next(((t, g) for t, g in groups if d in g), None)
        if group is None:
            pools.append((d.terrain, (d,)))
        elif d is group[1][0]:
            pools.append(group)
    return pools


def pool_name(demos) -> str:
    return "+".join(d.name for d in demos)


def pool_size(demos, max_batch: int | None = None, policies: int = 1) -> int:
    """Trials of a pool's demos (times the policies sharing it), capped at ``max_batch`` when given."""
    n = sum(d.size for d in demos) * policies
    return min(n, max_batch or n)




SHARE_ALL_UP_TO = 64


def batch_sizes(pools, max_batch=None, policies: int = 1) -> dict[str, int]:
    """Batch (slot count) per pool (``plan``'s pools, or plain demos: one pool each), keyed by
    ``pool_name``. Pools on one environment share batch sizes so they share compilations:
    up to ``SHARE_ALL_UP_TO`` trials (CPU-sized grids, where a compilation costs more than padding) all take
    the largest; otherwise the pools with at least a quarter of the largest size take the largest, the tiny
    ones (at most ``SHARE_ALL_UP_TO`` trials: tracking, joints, videos) the largest among the tiny ones, and
    the rest their own size - padding a pool to many times its size costs more steps (the step cost grows
    with the batch, on a CPU linearly) than one more compilation."""
    pools = [(p.terrain, (p,)) if isinstance(p, demos_lib.Demo) else p for p in pools]
    out = {}
    for terrain in dict.fromkeys(t for t, _ in pools):
        sizes = {pool_name(g): pool_size(g, max_batch, policies) for t, g in pools if t == terrain}
        big = max(sizes.values())
        small = {n: v for n, v in sizes.items() if big > SHARE_ALL_UP_TO and 4 * v < big}
        tiny = {n: v for n, v in small.items() if v <= SHARE_ALL_UP_TO}
        for n, v in sizes.items():
            if n in tiny:
                out[n] = max(tiny.values())
            elif n in small:
                out[n] = v
            else:
                out[n] = big
    return out


class Evaluator:
    """Caches environments and compiled rollouts across policies."""

    def __init__(self, config: EvalConfig = EvalConfig(), log=print):
        self.config = config
        self.log = log
        self._envs = {}
        self._rollouts = {}
        self.demos = demos_lib.make_demos(config.demos, quick=config.quick, trials=config.trials)

    def env(self, env_cfg):
        from mjx_biped.env.biped import BipedEnv
        key = json.dumps(env_cfg.to_dict(), sort_keys=True, default=str)
        if key not in self._envs:
            t = time.perf_counter()
            self._envs[key] = BipedEnv(env_cfg)
            self.log(f"  built the {env_cfg.terrain.kind} environment in {time.perf_counter() - t:.1f} s")
        return key, self._envs[key]

    def rollout(self, env_key, env, policy, varying=()):
        key = (env_key, policy.arch_key, tuple(varying))
        if key not in self._rollouts:
            self._rollouts[key] = Rollout(env, policy, self.config.segment_steps, varying=varying)
        return self._rollouts[key]

    def evaluate(self, policy, out_dir=None) -> dict:
        """Run every demo for ``policy``; returns ``{demo name: summary}`` plus ``"_meta"`` (``timings_s``
        per pool, ``grid_sizes`` per demo with its pool)."""
        return self.evaluate_many([policy], [out_dir])[0]

    def evaluate_many(self, policies, out_dirs=None) -> list[dict]:
        """``evaluate`` for several policies: those that can share a batch (``batch_groups``: one network
        architecture, environments that differ at most in member-data fields) run every pool as ONE batch
        of all their trials (``Rollout.run_many`` with a list of policies); the results of each are those of
        evaluating it alone (up to float round-off of the batch size). Returns one result per policy, in order;
        ``out_dirs[i]`` (optional) receives policy i's files."""
        policies = list(policies)
        out_dirs = list(out_dirs) if out_dirs is not None else [None] * len(policies)
        if len(out_dirs) != len(policies):
            raise ValueError(f"{len(policies)} policies but {len(out_dirs)} output directories")
        results = [None] * len(policies)
        for group in batch_groups(policies):
            for i, res in zip(group, self._evaluate_batch([policies[i] for i in group],
                                                          [out_dirs[i] for i in group])):
                results[i] = res
                if out_dirs[i] is not None:
                    save(res, Path(out_dirs[i]))
        return results

    def _evaluate_batch(self, policies, out_dirs=None) -> list[dict]:
        """One batch of policies through every pool; after each pool, each policy's results so far are saved to
        its ``out_dirs`` entry (``_save_partial``), so an evaluation stopped by a timeout keeps its finished
        pools."""
        cfg = self.config.resolved()
        P = len(policies)
        pools = plan(self.demos, cfg.merge_table)
        metas = [{"policy": p.label, "group": p.group, "source": p.source, "fingerprint": p.fingerprint(),
                  "train_config": p.config.to_dict(),
                  "timings_s": {}, "grid_sizes": {}, "pools": {}, "env_configs": {}, "eval_config": cfg.to_dict(),
                  "evaluated_with": [q.label for q in policies]} for p in policies]
        results = [{} for _ in policies]
        batch_for = batch_sizes(pools, cfg.max_batch, P) if cfg.share_batch else \
            {pool_name(g): pool_size(g, cfg.max_batch, P) for _, g in pools}
        envs = {}
        for terrain in dict.fromkeys(t for t, _ in pools):
            on = [d for t, g in pools if t == terrain for d in g]
            ecfgs = [env_config_for(p, terrain, on, cfg.noisy_contact, cfg.solver_options(), cfg.env_overrides)
                     for p in policies]
            varying = varying_fields(ecfgs) if P > 1 else ()
            envs[terrain] = (*self.env(ecfgs[0]), varying, member_values(ecfgs, varying))
            for meta, ecfg in zip(metas, ecfgs):
                meta["env_configs"][terrain] = ecfg.to_dict()
        for terrain, group in pools:
            name = pool_name(group)
            env_key, env, varying, values = envs[terrain]
            ro = self.rollout(env_key, env, policies[0], varying)
            who = policies[0].label[:28] if P == 1 else f"{P} policies"
            bar = _bar(f"{who} | {name}", cfg.progress)
            out = ro.run_many(group, policies if P > 1 else policies[0], seed=cfg.seed, batch=batch_for[name],
                              max_batch=cfg.max_batch, progress=bar, early_stop=cfg.early_stop,
                              shrink=cfg.shrink, **({"values": values} if P > 1 else {}))
            if bar is not None:
                bar.close()
            for policy, traces, meta, res in zip(policies, out if P > 1 else [out], metas, results):
                tr0 = traces[group[0].name]
                meta["timings_s"][name] = tr0["wall_s"]
                meta["pools"][name] = {"environment": terrain, "demos": [d.name for d in group],
                                       "trials": pool_size(group) * P, "policies": P,
                                       "batches": list(tr0["batches"]), "segments": tr0["segments"],
                                       "env_steps": tr0["env_steps"],
                                       "segment_log": [list(x) for x in tr0["segment_log"]],
                                       "wall_s": tr0["wall_s"], "host_s": tr0["host_s"]}
                for d in group:
                    tr = traces[d.name]
                    # env gives the summaries the reference; the policies' member-data fields do not change it
                    summary = d.summarise(tr, env.config.ctrl_dt_s, env=env)
                    summary["grid"] = {"axes": {n: np.asarray(v).tolist() for n, v in d.axes},
                                       "shape": list(d.shape), "duration_s": d.duration_s,
                                       "warmup_s": d.warmup_s, "description": d.description,
                                       "environment": terrain, "pool": name}
                    res[d.name] = summary
                    meta["grid_sizes"][d.name] = {"trials": d.size, "steps": d.n_steps(env.config.ctrl_dt_s),
                                                  "trial_steps": tr["trial_steps"], "pool": name,
                                                  "batch": tr["batch"]}
                    self.log(f"  {policy.label[:40]} | {d.name}: {d.size} trials x "
                             f"{d.n_steps(env.config.ctrl_dt_s)} steps ({terrain} environment, pool {name}); "
                             + " ".join(f"{k}={_fmt(v)}" for k, v in summary["scalars"].items()))
            tr0 = (out[0] if P > 1 else out)[group[0].name]
            self.log(f"  pool {name}: {pool_size(group) * P} trials ({P} polic{'y' if P == 1 else 'ies'}), "
                     f"batches {list(tr0['batches'])}, {tr0['segments']} segments in {tr0['wall_s']:.1f} s")
            for out_dir, res, meta in zip(out_dirs or [None] * P, results, metas):
                if out_dir is not None:
                    _save_partial(res, meta, Path(out_dir))
        for policy, res, meta in zip(policies, results, metas):
            if "walk" in res:
                verdict = demos_lib.walk_verdict(res["walk"]["scalars"], res.get("joints", {}).get("scalars"),
                                                 policy.env_overrides)
                res["walk"]["scalars"].update(verdict)
                self.log(f"  {policy.label[:40]} | walk test: " + " ".join(f"{k}={_fmt(v)}"
                                                                          for k, v in verdict.items()))
            res["_meta"] = meta
        return results


def _static_env(ecfg) -> str:
    from mjx_biped.env.config import MEMBER_DATA_FIELDS
    from mjx_biped.ppo.population import static_env
    return json.dumps(static_env(ecfg, MEMBER_DATA_FIELDS), sort_keys=True, default=str)


def varying_fields(ecfgs) -> tuple[str, ...]:
    """The member-data fields whose values differ between these environment configs."""
    from mjx_biped.env.config import MEMBER_DATA_FIELDS
    from mjx_biped.ppo.population import differing_fields
    return differing_fields(ecfgs, MEMBER_DATA_FIELDS)


def member_values(ecfgs, fields) -> dict:
    """The ``fields`` of each policy's environment config, stacked (the rows of ``Rollout.run_many``'s values)."""
    from mjx_biped.ppo.population import stacked_values
    return stacked_values(ecfgs, fields)


def batch_groups(policies) -> list[list[int]]:
    """Indices of the policies that can share a batch: one network architecture and, on every terrain,
    environments that differ at most in member-data fields (``MEMBER_DATA_FIELDS``)."""
    from mjx_biped.env.config import EnvConfig
    out: dict = {}
    for i, p in enumerate(policies):
        try:
            env = _static_env(EnvConfig.build(p.env_overrides))
        except (TypeError, ValueError) as e:
            raise ValueError(f"policy {p.label!r}: its training env_overrides {p.env_overrides} do not fit this "
                             f"EnvConfig: {e}") from e
        out.setdefault((p.arch_key, env), []).append(i)
    return list(out.values())


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _bar(desc, enabled):
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=1, desc=desc, unit="seg", leave=True, dynamic_ncols=True)


def save(results: dict, out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    scalars = {}
    for name, summ in results.items():
        if name.startswith("_"):
            continue
        np.savez_compressed(out_dir / f"{name}.npz", **{k: np.asarray(v) for k, v in summ["arrays"].items()})
        scalars[name] = {"scalars": summ["scalars"], "grid": summ["grid"]}
    doc = {"demos": scalars, **results["_meta"]}
    tmp = out_dir / "results.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1, default=_json_default))
    tmp.replace(out_dir / "results.json")
    return out_dir / "results.json"


def _save_partial(results: dict, meta: dict, out_dir: Path) -> None:
    """``save`` of the demos finished so far, with ``"partial": true`` in the metadata (the final ``save``
    replaces it). The walk test waits for the end: its verdict needs the joints demo, which may come in a later
    pool."""
    done = {k: v for k, v in results.items() if k != "walk"}
    if done:
        save({**done, "_meta": {**meta, "partial": True}}, out_dir)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def load_results(out_dir: Path) -> dict:
    """Read back what ``save`` wrote: ``{demo: {"scalars", "grid", "arrays"}}`` plus ``"_meta"``."""
    out_dir = Path(out_dir)
    doc = json.loads((out_dir / "results.json").read_text())
    res = {}
    for name, s in doc.pop("demos").items():
        with np.load(out_dir / f"{name}.npz", allow_pickle=False) as z:
            res[name] = {"scalars": s["scalars"], "grid": s["grid"], "arrays": {k: z[k] for k in z.files}}
    res["_meta"] = doc
    return res
