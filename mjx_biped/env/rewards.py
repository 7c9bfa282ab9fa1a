"""Reward terms of the paper (Sec. "Reward Design"), each a small pure jnp function of named quantities.

    r = w_imitation r_imitation + w_gait r_gait,   w_imitation = 1 - alpha p,  w_gait = 1 + alpha p
    r_imitation = sum over hip, knee, ankle of  w_pos exp(-k_pos ||(dq_r, dq_l)||) + w_vel exp(-k_vel ||(dqd_r, dqd_l)||)
                  + w_torso exp(-k_torso |pitch|)
    r_gait = r_alive + r_contact + r_speed - r_torque

Conventions: ``height_m`` is the torso CoM's height above the terrain directly under it (world vertical);
``pitch_rad`` the torso pitch relative to the world; ``dq``/``dqd`` are reference minus actual for the six
leg joints in gait order (right hip, knee, ankle, left hip, knee, ankle); foot quantities are indexed
(right, left). Gait phases: 0 double support, 1 right swing, 2 left swing, 3 flight.
The torso term is not in the paper (its w_torso is 0 in every paper configuration): it imitates the upright
trunk of the human data, which the joint references leave free, since a policy with the world-actuated torso can
hold any lean for a small torque penalty.
All numbers come from a ``RewardConfig`` (``cfg``: an ``EnvConfig``'s ``reward`` group); the step's terms are returned by ``terms`` as a dict and
summed by ``total``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

DOUBLE_SUPPORT, RIGHT_SWING, LEFT_SWING, FLIGHT = 0, 1, 2, 3
JOINT_KINDS = ("hip", "knee", "ankle")
IMITATION_TERMS = (tuple(f"imitation_{k}_{w}" for k in JOINT_KINDS for w in ("pos", "vel"))
                   + ("imitation_torso_pos",))
GAIT_TERMS = ("alive", "contact", "speed", "torque")
TERMS = IMITATION_TERMS + GAIT_TERMS
# the sign with which each term (as ``terms`` returns it) enters r_gait / r_imitation: the torque term is a
# positive penalty, subtracted
SIGN_IN_REWARD = {k: (-1.0 if k == "torque" else 1.0) for k in TERMS}


def bilateral_exp(err_right, err_left, weight, exp_scale):
    """weight * exp(-exp_scale * sqrt(err_right^2 + err_left^2))."""
    return weight * jnp.exp(-exp_scale * jnp.sqrt(err_right ** 2 + err_left ** 2))


def imitation(dq, dqd, pitch_rad, cfg) -> dict:
    """The imitation terms from the joints' position and velocity errors ``[6]`` (gait order) and the torso
    pitch (its reference is upright, 0)."""
    out = {"imitation_torso_pos": cfg.torso_pitch_weight * jnp.exp(-cfg.torso_pitch_exp_scale * jnp.abs(pitch_rad))}
    for j, kind in enumerate(JOINT_KINDS):
        out[f"imitation_{kind}_pos"] = bilateral_exp(dq[j], dq[3 + j], cfg.imitation_pos_weights[j],
                                                     cfg.imitation_pos_exp_scale)
        out[f"imitation_{kind}_vel"] = bilateral_exp(dqd[j], dqd[3 + j], cfg.imitation_vel_weights[j],
                                                     cfg.imitation_vel_exp_scale)
    return out


def terminated(height_m, pitch_rad, cfg):
    """Early termination: |pitch| above its limit or the height outside the allowed range (bool)."""
    return termination_cause(height_m, pitch_rad, True, cfg) > 0


# Why an episode ended early, as ``termination_cause`` codes (the index into this tuple): "high" is the torso
# above the allowed height over the terrain directly under it, which on rough ground can be a trough under a
# walker that did not fall; "non-finite" a state the physics could not integrate.
TERMINATION_CAUSES = ("none", "pitch", "low", "high", "non-finite")


def termination_cause(height_m, pitch_rad, finite, cfg):
    """The first rule of ``TERMINATION_CAUSES`` that ends the episode (non-finite state, |pitch| over its
    limit, torso too low, too high), 0 where ``terminated`` does not hold and the state is finite (int32)."""
    lo, hi = cfg.terminate_height_range_m
    finite = jnp.asarray(finite, bool)
    return jnp.select([~finite, jnp.abs(pitch_rad) > cfg.terminate_pitch_rad, height_m < lo, height_m > hi],
                      [4, 1, 2, 3], 0).astype(jnp.int32)


def alive(height_m, pitch_rad, cfg):
    """+alive_reward inside the band, alive_band_penalty outside it; the termination reward when terminated
    and the preset puts it into the alive term ("alive_term")."""
    lo, hi = cfg.alive_band_m
    r = jnp.where((height_m >= lo) & (height_m <= hi), cfg.alive_reward, cfg.alive_band_penalty)
    if cfg.termination_reward_mode == "alive_term":
        r = jnp.where(terminated(height_m, pitch_rad, cfg), cfg.termination_reward, r)
    return r


def gait_phase(force_n, threshold_n):
    """Gait phase from the feet's normal forces ``[2]`` (right, left): a foot is loaded at >= threshold."""
    loaded_r, loaded_l = force_n[0] >= threshold_n, force_n[1] >= threshold_n
    return jnp.where(loaded_r & loaded_l, DOUBLE_SUPPORT,
                     jnp.where(loaded_l, RIGHT_SWING, jnp.where(loaded_r, LEFT_SWING, FLIGHT)))


def contact(force_n, count, clearance_m, cfg):
    """The contact term from foot normal forces ``[2]`` (N), active contact-point counts ``[2]`` and the
    feet's heights above the terrain under them ``[2]`` (m), times ``contact_weight``."""
    phase = gait_phase(force_n, cfg.contact_force_threshold_n)
    sig = jax.nn.sigmoid
    ds = sig(cfg.double_support_gain * ((count[0] + count[1]) - 4.0))
    swing = lambda s, stance: (0.5 * sig(-cfg.swing_clearance_gain * jnp.abs(clearance_m[s] - cfg.swing_clearance_m))
                               + 0.5 * sig(cfg.stance_count_gain * (count[stance] - 2.0)))
    return cfg.contact_weight * jnp.select([phase == DOUBLE_SUPPORT, phase == RIGHT_SWING, phase == LEFT_SWING],
                                           [ds, swing(0, 1), swing(1, 0)], 0.0)


def speed(v_mps, v_cmd_mps, cfg):
    """speed_weight exp(-speed_exp_scale |v - v_cmd|), v the finite-difference forward speed."""
    return cfg.speed_weight * jnp.exp(-cfg.speed_exp_scale * jnp.abs(v_mps - v_cmd_mps))


def torque(tau_nm, cfg):
    """The (positive) torque penalty torque_scale * sum or mean of |tau| (N m) over the actuated joints."""
    a = jnp.abs(tau_nm)
    return cfg.torque_scale * (jnp.sum(a) if cfg.torque_reduction == "sum" else jnp.mean(a))


def decay_weights(progress, cfg):
    """(w_imitation, w_gait) at training progress p in [0, 1]."""
    p = jnp.clip(progress, 0.0, 1.0)
    return 1.0 - cfg.imitation_decay_alpha * p, 1.0 + cfg.imitation_decay_alpha * p


def terms(dq, dqd, height_m, pitch_rad, force_n, count, clearance_m, v_mps, v_cmd_mps, tau_nm, cfg) -> dict:
    out = imitation(dq, dqd, pitch_rad, cfg)
    out["alive"] = alive(height_m, pitch_rad, cfg)
    out["contact"] = contact(force_n, count, clearance_m, cfg)
    out["speed"] = speed(v_mps, v_cmd_mps, cfg)
    out["torque"] = torque(tau_nm, cfg)
    return out


def total(t: dict, progress, is_terminated, cfg):
    """Weighted sum of the terms (torque enters with a minus sign); -100 assigned on termination with the
    "assigned" mode. With ``imitation_reward=False`` (the PPO baseline) the imitation terms are left out."""
    w_im, w_gait = decay_weights(progress, cfg)
    r_im = jnp.where(cfg.imitation_reward, sum(t[k] for k in IMITATION_TERMS), 0.0)
    r_gait = sum(SIGN_IN_REWARD[k] * t[k] for k in GAIT_TERMS)
    r = w_im * r_im + w_gait * r_gait
    if cfg.termination_reward_mode == "assigned":
        r = jnp.where(is_terminated, cfg.termination_reward, r)
    return r
