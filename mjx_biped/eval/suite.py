"""Run the demos for one or several policies and store the results (what ``eval.py`` calls).

For each policy: its training environment config (``env_overrides`` of its checkpoint) with the evaluation's
terrain, commands and durations replacing the training distributions; one environment per terrain kind
("plane": flat and ramps, with the tracking demo's command knots; "noisy": the height-field planes) and one
compiled ``Rollout`` per (environment, network architecture). Demos on one environment are padded to shared
batch sizes (``batch_sizes``) so they share compilations.

Outputs under ``out/<policy slug>/``: ``<demo>.npz`` (the summary arrays) and ``results.json`` (scalars,
timings, the policy's source and config, the environment configs used).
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
    noisy_contact: str = "planes"         # contact model of the noisy planes (EnvConfig.noisy_contact)

    def to_dict(self):
        return dataclasses.asdict(self)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "policy"


def env_config_for(policy, terrain: str, demo_list, noisy_contact: str = "planes"):
    from mjx_biped.env.config import EnvConfig
    on = [d for d in demo_list if d.terrain == terrain]
    knots = 1
    for d in on:
        if d.profile_mps is not None:
            knots = max(knots, len(d.profile_mps))
    over = dict(policy.env_overrides)
    over.update(terrain=terrain, ramp_range_deg=(0.0, 0.0),
                episode_length_s=max(d.duration_s for d in on), command_knots=knots,
                command_knot_dt_s=demos_lib.TRACKING_KNOT_DT_S)
    if terrain == "noisy":
        over["noisy_contact"] = noisy_contact
    try:
        return EnvConfig(**over)
    except TypeError as e:
        raise ValueError(f"policy {policy.label!r}: its training env_overrides {policy.env_overrides} do not fit "
                         f"this EnvConfig: {e}") from e


SHARE_ALL_UP_TO = 64


def batch_sizes(demo_list, max_batch=None) -> dict[str, int]:
    """Batch (slot count) per demo. Demos on one environment share batch sizes so they share compilations:
    up to ``SHARE_ALL_UP_TO`` trials (CPU-sized grids, where a compilation costs more than padding) all take
    the largest; otherwise the demos with at least a quarter of the largest size take the largest, the tiny
    ones (at most ``SHARE_ALL_UP_TO`` trials: tracking, joints, videos) the largest among the tiny ones, and
    the rest their own size - padding a demo to many times its size costs more steps (the step cost grows
    with the batch, on a CPU linearly) than one more compilation."""
    out = {}
    for terrain in dict.fromkeys(d.terrain for d in demo_list):
        sizes = {d.name: min(d.size, max_batch or d.size) for d in demo_list if d.terrain == terrain}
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
            self.log(f"  built the {env_cfg.terrain} environment in {time.perf_counter() - t:.1f} s")
        return key, self._envs[key]

    def rollout(self, env_key, env, policy):
        key = (env_key, policy.arch_key)
        if key not in self._rollouts:
            self._rollouts[key] = Rollout(env, policy, self.config.segment_steps)
        return self._rollouts[key]

    def evaluate(self, policy, out_dir=None) -> dict:
        """Run every demo for ``policy``; returns ``{demo name: summary}`` plus ``"_meta"``."""
        cfg = self.config
        results, meta = {}, {"policy": policy.label, "group": policy.group, "source": policy.source,
                             "train_config": policy.config.to_dict(), "timings_s": {}, "grid_sizes": {},
                             "env_configs": {}}
        batch_for = batch_sizes(self.demos, cfg.max_batch) if cfg.share_batch else \
            {d.name: min(d.size, cfg.max_batch or d.size) for d in self.demos}
        envs = {}
        for terrain in dict.fromkeys(d.terrain for d in self.demos):
            ecfg = env_config_for(policy, terrain, self.demos, self.config.noisy_contact)
            envs[terrain] = self.env(ecfg)
            meta["env_configs"][terrain] = ecfg.to_dict()
        for d in self.demos:
            env_key, env = envs[d.terrain]
            ro = self.rollout(env_key, env, policy)
            bar = _bar(f"{policy.label[:28]} | {d.name}", cfg.progress)
            traces = ro.run(d, policy, seed=cfg.seed, batch=batch_for[d.name], max_batch=cfg.max_batch,
                            progress=bar, early_stop=cfg.early_stop)
            if bar is not None:
                bar.close()
            summary = d.summarise(traces, env.config.ctrl_dt_s)
            summary["grid"] = {"axes": {n: np.asarray(v).tolist() for n, v in d.axes}, "shape": list(d.shape),
                               "duration_s": d.duration_s, "warmup_s": d.warmup_s, "description": d.description}
            results[d.name] = summary
            meta["timings_s"][d.name] = traces["wall_s"]
            meta["grid_sizes"][d.name] = {"trials": d.size, "batch": traces["batch"],
                                          "steps": d.n_steps(env.config.ctrl_dt_s), "segments": traces["segments"],
                                          "env_steps": traces["env_steps"], "trial_steps": traces["trial_steps"]}
            self.log(f"  {d.name}: {d.size} trials x {d.n_steps(env.config.ctrl_dt_s)} steps, batch {traces['batch']}, "
                     f"{traces['segments']} segments in {traces['wall_s']:.1f} s; "
                     + " ".join(f"{k}={_fmt(v)}" for k, v in summary["scalars"].items()))
        results["_meta"] = meta
        if out_dir is not None:
            save(results, Path(out_dir))
        return results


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
