"""The 55-D observation of the paper's Table 1, in its order, scaled as the authors do.

``OBS_LAYOUT`` is the one definition: (name, size, scale description). ``OBS_SLICES[name]`` is the slice of
each component. Scaling (authors' code): speeds / 3 (m/s), angles / pi (rad), joint velocities / 10 (rad/s),
previous action = previous target torque / max torque (in [-1, 1]); the ramp angle is in radians, unscaled.
``q`` and ``qdot`` are the seven joints in ``JOINT_NAMES`` order (torso pitch relative to the world first);
references are the six leg joints. With ``torso_actuation="none"`` the torso entry of ``a_{t-1}`` is 0, so
the layout is the same in both modes.
"""

from __future__ import annotations

import jax.numpy as jnp

OBS_LAYOUT = (
    ("v_cmd", 1),          # commanded forward speed / 3
    ("ramp", 1),           # ramp pitch angle (rad)
    ("v_com", 1),          # measured forward speed of the torso CoM / 3
    ("q_prev", 7),         # q_{t-1} / pi (previous control step)
    ("q", 7),              # q_t / pi
    ("q_ref", 6),          # qhat_t / pi
    ("q_ref_next", 6),     # qhat_{t+1} / pi (one control step, 10 ms, ahead)
    ("q_ref_next10", 6),   # qhat_{t+10} / pi (ten control steps, 100 ms, ahead)
    ("action_prev", 7),    # a_{t-1} = previous target torque / max torque
    ("qdot", 7),           # qdot_t / 10
    ("qdot_ref", 6),       # qhatdot_t / 10
)


def _slices():
    out, i = {}, 0
    for name, n in OBS_LAYOUT:
        out[name] = slice(i, i + n)
        i += n
    return out, i


OBS_SLICES, OBS_SIZE = _slices()
assert OBS_SIZE == 55

SPEED_SCALE = 1.0 / 3.0
ANGLE_SCALE = 1.0 / jnp.pi
JOINT_VEL_SCALE = 1.0 / 10.0


def build(v_cmd_mps, ramp_rad, v_com_mps, q_prev, q, q_ref, q_ref_next, q_ref_next10, action_prev, qdot, qdot_ref):
    """Concatenate the scaled components (unbatched: scalars and vectors of the sizes in OBS_LAYOUT)."""
    parts = dict(
        v_cmd=jnp.atleast_1d(v_cmd_mps) * SPEED_SCALE, ramp=jnp.atleast_1d(ramp_rad),
        v_com=jnp.atleast_1d(v_com_mps) * SPEED_SCALE, q_prev=q_prev * ANGLE_SCALE, q=q * ANGLE_SCALE,
        q_ref=q_ref * ANGLE_SCALE, q_ref_next=q_ref_next * ANGLE_SCALE, q_ref_next10=q_ref_next10 * ANGLE_SCALE,
        action_prev=action_prev, qdot=qdot * JOINT_VEL_SCALE, qdot_ref=qdot_ref * JOINT_VEL_SCALE)
    for name, n in OBS_LAYOUT:
        if parts[name].shape != (n,):
            raise ValueError(f"observation component {name!r} has shape {parts[name].shape}, expected ({n},)")
    return jnp.concatenate([parts[name].astype(jnp.float32) for name, _ in OBS_LAYOUT])


def component(obs, name):
    """One component of an observation ``[..., 55]`` (still scaled)."""
    return obs[..., OBS_SLICES[name]]
