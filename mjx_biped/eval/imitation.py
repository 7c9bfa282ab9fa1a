"""Imitation quality: how closely a policy's walk follows the human reference, and the walk test's criterion.

The paper's claim is human-imitated walking, so every evaluation that runs the joints demo reports, at each of
``SPEEDS_MPS`` on flat ground: the per-joint imitation RMSE (deg) of the phase-binned mean gait against the
generator's reference (what the policy was rewarded for following) and against the gait data (the corpus
cycles closest in speed: what the reference was fitted to), the step RMSE against the reference, and the
torso pitch (``mjx_biped.eval.metrics`` defines each). Scalars are named ``<what>_<speed>mps``, e.g.
``ref_knee_rmse_deg_1.2mps``; ``HEADLINE_SPEED_MPS`` gives the Table-1 columns.

Walk-test criterion (``CRITERION``): a configuration trained with the full imitation reward (imitation terms
on, no decay, reference observed: config1, norsi, config2, config3) passes the walk test only if, at
``HEADLINE_SPEED_MPS``, its imitation RMSE against the reference is within the limits for hip, knee and ankle
and its mean |torso pitch| within its limit. The decay ablations, the PPO baseline and ``noref`` report the
same numbers without the criterion.
"""

from __future__ import annotations

import math

import numpy as np

from mjx_biped.eval import metrics as M

SPEEDS_MPS = (0.6, 1.2, 1.8)
HEADLINE_SPEED_MPS = 1.2
DATA_CYCLES = 20            # gait data at a speed: the mean of the corpus cycles closest to it
# walk-test limits at HEADLINE_SPEED_MPS (deg): imitation RMSE against the reference, and mean |torso pitch|
CRITERION = {"hip": 3.0, "knee": 5.0, "ankle": 10.0, "torso_pitch_mean_abs": 5.0}


def speed_key(speed_mps: float) -> str:
    return f"{float(speed_mps):g}mps"


def gait_data_at(speed_mps: float, n_cycles: int = DATA_CYCLES, corpus=None):
    """Mean and SD ``[32, 6]`` (rad, gait order) of the ``n_cycles`` cycles of ``corpus`` (default: the shipped
    corpus) closest in speed to ``speed_mps``, and their speeds."""
    from mjx_biped.gait import cycles, normative
    if corpus is None:
        corpus = cycles.GaitCorpus.load(normative.CORPUS_PATH)
    order = np.argsort(np.abs(corpus.speed_mps - speed_mps))[:n_cycles]
    data = corpus.cycles_rad[order]
    return data.mean(0), data.std(0), corpus.speed_mps[order]


def cycle_at_phase(samples_rad, phase) -> np.ndarray:
    """A cycle sampled at 32 phases ``[32, 6]`` evaluated at ``phase [P]`` by the trigonometric interpolant
    of ``mjx_biped.gait.fourier`` (the representation the generator uses). ``[P, 6]``."""
    from mjx_biped.gait import fourier
    c = fourier.encode(np.asarray(samples_rad, np.float64))
    q, _ = fourier.evaluate(np.real(c).astype(np.float32), np.imag(c).astype(np.float32),
                            np.asarray(phase, np.float32))
    return np.asarray(q, np.float64)


def criterion_applies(env_overrides: dict) -> bool:
    """True for configurations trained with the full imitation reward (a training config's ``env_overrides``
    of the biped, any spelling ``EnvConfig.build`` accepts): imitation terms rewarded, no imitation decay,
    reference in the observation."""
    from mjx_biped.env.config import EnvConfig
    cfg = EnvConfig.build(env_overrides)
    return (bool(cfg.reward.imitation_reward) and float(cfg.reward.imitation_decay_alpha) == 0
            and bool(cfg.reference_in_observation))


def summarise(q7_rad, phase, terminated, speed_per_trial_mps, warmup_steps, reference_fn,
              n_bins: int = M.N_PHASE_BINS, data_fn=gait_data_at) -> dict:
    """Imitation results of a constant-speed flat walk, per speed.

    ``q7_rad [N, T + 1, 7]`` (``JOINT_NAMES`` order), ``phase [N, T + 1]`` (reference phase after each step),
    ``terminated [N, T + 1]``, ``speed_per_trial_mps [N]``; ``reference_fn(speed_mps, phase) -> [..., 6]``
    the reference's leg angles (rad, gait order); ``data_fn(speed_mps) -> (mean [32, 6], sd, speeds)``.
    Returns ``{"scalars", "arrays"}``; arrays are stacked over the sorted distinct speeds."""
    q7, ph = np.asarray(q7_rad, float), np.asarray(phase, float)
    speeds = np.asarray(speed_per_trial_mps, float)
    if q7.ndim != 3 or q7.shape[2] != 7 or q7.shape[:2] != ph.shape or speeds.shape != ph.shape[:1]:
        raise ValueError(f"expected q7 [N, T + 1, 7], phase [N, T + 1], speeds [N]; got {q7.shape}, {ph.shape}, "
                         f"{speeds.shape}")
    valid = M.analysed_steps(terminated, warmup_steps)
    centres = M.bin_centres(n_bins)
    scalars, arrays = {}, {k: [] for k in ("q_mean_rad", "q_sd_rad", "q_ref_rad", "data_mean_rad", "data_sd_rad",
                                             "bin_count")}
    distinct = np.unique(speeds)
    for v in distinct:
        rows = speeds == v
        key = speed_key(v)
        q, p, ok = q7[rows], ph[rows], valid[rows]
        d_mean, d_sd, _ = data_fn(float(v))
        # the targets at every step's phase, binned like the joints: each bin compares the mean of the same steps
        ref = np.asarray(reference_fn(float(v), p), float)                               # [n, T + 1, 6]
        data = cycle_at_phase(d_mean, p.ravel()).reshape(ref.shape)
        binned = lambda x: M.phase_binned(x, p, ok, n_bins)[0]
        mean, sd, count = M.phase_binned(q, p, ok, n_bins)
        step_err = M.rmse_deg(q[..., 1:][ok], ref[ok], axis=0) if ok.any() else np.full(6, np.nan)
        for name, per_joint in (("ref", M.rmse_deg(binned(q[..., 1:] - ref), 0.0 * mean[:, 1:])),
                                ("data", M.rmse_deg(binned(q[..., 1:] - data), 0.0 * mean[:, 1:])),
                                ("step", step_err)):
            for kind, val in M.leg_kinds(per_joint).items():
                scalars[f"{name}_{kind}_rmse_deg_{key}"] = val
        for k, val in M.torso_pitch_deg(q[..., 0], ok).items():
            scalars[f"torso_pitch_{k}_deg_{key}"] = val
        scalars[f"imitation_steps_{key}"] = int(ok.sum())
        for k, val in (("q_mean_rad", mean), ("q_sd_rad", sd), ("q_ref_rad", np.asarray(reference_fn(float(v), centres))),
                       ("data_mean_rad", cycle_at_phase(d_mean, centres)),
                       ("data_sd_rad", cycle_at_phase(d_sd, centres)), ("bin_count", count)):
            arrays[k].append(np.asarray(val, float))
    arrays = {k: np.stack(v) for k, v in arrays.items()}
    arrays.update(phase=centres, speed_mps=distinct)
    return {"scalars": scalars, "arrays": arrays}


def headline(scalars: dict, speed_mps: float = HEADLINE_SPEED_MPS) -> dict:
    """{hip, knee, ankle (RMSE against the reference), torso_pitch_mean_abs, torso_pitch_peak_abs} (deg) at
    ``speed_mps`` from a joints summary's scalars; NaN where absent."""
    key = speed_key(speed_mps)
    out = {k: float(scalars.get(f"ref_{k}_rmse_deg_{key}", math.nan)) for k in M.LEG_JOINT_KINDS}
    out["torso_pitch_mean_abs"] = float(scalars.get(f"torso_pitch_mean_abs_deg_{key}", math.nan))
    out["torso_pitch_peak_abs"] = float(scalars.get(f"torso_pitch_peak_abs_deg_{key}", math.nan))
    return out


def verdict(scalars: dict, speed_mps: float = HEADLINE_SPEED_MPS) -> dict:
    """The imitation criterion on a joints summary's scalars: ``{"imitation_pass": bool, "imitation_failed":
    [names over their limit]}``; a missing or NaN value fails."""
    h = headline(scalars, speed_mps)
    failed = [k for k, limit in CRITERION.items() if not (math.isfinite(h[k]) and h[k] <= limit)]
    return {"imitation_pass": not failed, "imitation_failed": failed}
