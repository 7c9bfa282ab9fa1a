"""The walking environment: Brax ``Env`` API on the MJX (JAX) pipeline.

One control step (100 Hz) = ``n_substeps`` (10) MuJoCo steps of 1 ms. The action ``[-1, 1]^nu`` (7 with
``torso_actuation="world"``: torso, right hip, knee, ankle, left hip, knee, ankle; 6 without the torso) is
scaled by the max torques and low-pass filtered every substep: ``tau = g target + (1 - g) tau_prev``.

World-frame quantities (all terrains): ``x_m`` = torso CoM x (qpos[0]); ``height_m`` = torso CoM z minus
``terrain.ground_height`` at that x (the height above the terrain directly under the torso); ``pitch`` =
qpos[2], relative to the world vertical; speed for the reward = finite difference of the torso CoM x over the
control step (10 ms); ``v_com`` in the observation = the torso CoM's instantaneous x velocity (qvel[0]).

Per-environment episode parameters (chosen at reset, fixed for the episode, all in ``state.info``):
commanded speed (a constant, or a profile of ``command_knots`` knots every ``command_knot_dt_s`` seconds,
linearly interpolated), ramp angle (plane terrain: the floor's ``geom_quat`` is set per environment inside
the vmapped step; noisy terrain with the per-sphere planes: added to the profile, ``contact_profile``, so
amplitude 0 with a ramp is the plane terrain's ramp; the config's draw stays (0, 0) there, explicit
``ramp_rad`` at reset sets it), noisy-plane row and amplitude (noisy terrain: the per-sphere ground planes are posed on
the environment's profile before every physics step, or with ``noisy_contact="hfield"`` the profile is the
environment's ``hfield_data``; see ``mjx_biped.terrain``).
``reset(rng)`` draws them from the config's distributions; ``reset(rng, speed_mps=..., ...)`` sets them.

``state.info``: ``phase`` (reference phase, cycles; advanced each step by ctrl_dt / period(current command)),
``progress`` (training progress p in [0, 1] for the imitation decay; the trainer overwrites it), ``step``
(control steps since reset), ``truncation`` (1.0 on the step that reaches the episode length without
termination), ``time_s``, ``speed_cmd_mps``, ``speed_knots_mps``, ``ramp_rad``, ``terrain_id``,
``terrain_amplitude_m``, ``tau_nm`` (filtered torques of the last substep), ``action_prev``, ``q_prev``,
``phase_start`` (the RSI phase drawn at reset), ``rng``, ``termination_cause`` (why the step terminated: an
index into ``rewards.TERMINATION_CAUSES``, 0 while running). ``state.done`` = terminated or truncated (no auto-reset
here; the trainer resets, or Brax's ``AutoResetWrapper``: see ``_restart_info``).
``state.metrics``: ``reward/<term>`` for every term of ``rewards.TERMS``, ``x_m``, ``height_m``,
``speed_mps`` (finite difference), ``speed_cmd_mps``, ``pitch_rad``, ``terminated``, ``gait_phase``,
``force_right_n``, ``force_left_n``; keys a wrapper added to ``state.metrics`` are kept.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.envs.base import Env, State
from mujoco import mjx

from mjx_biped import grid
from mjx_biped import model as model_lib
from mjx_biped import mjx_solver
from mjx_biped import terrain as terrain_lib
from mjx_biped.env import observation as obs_lib
from mjx_biped.env import rewards as rew
from mjx_biped.env.config import MEMBER_DATA_FIELDS, EnvConfig, env_with_member_values
from mjx_biped.gait import fourier
from mjx_biped.gait import reference as ref_lib

# Joint limits of the MJCF (JOINT_NAMES order); RSI clips reference angles to these, 1 mrad inside.
_RSI_LIMIT_MARGIN_RAD = 1e-3


class LinearFeedback(NamedTuple):
    """A torque law for ``BipedEnv.step_feedback``: ``bias_nm [nu] + gain_q [nu, 7] @ q + gain_qd [nu, 7] @ qdot``
    (N m, N m / rad, N m s / rad; rows in actuator order, columns the seven joints in ``JOINT_NAMES`` order)."""
    bias_nm: jax.Array
    gain_q: jax.Array
    gain_qd: jax.Array


class BipedEnv(Env):
    """Planar biped walking at a commanded speed, imitating the gait generator's reference."""

    def __init__(self, config: Optional[EnvConfig] = None, generator=None, **overrides):
        """``config`` (default ``EnvConfig()``) with ``overrides``: keyword fields of the top level, group dicts
        (``terrain={"kind": "noisy"}``) or names of the flat layout (``EnvConfig.build``); ``generator`` the gait
        generator of the reference (default: the shipped one)."""
        if config is None:
            config = EnvConfig.build(overrides)
        elif overrides:
            config = config.replace(overrides)
        if not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(config).__name__}")
        self.config = cfg = config
        self.generator = ref_lib.load_default() if generator is None else generator

        hfield = terrain_lib.HFIELD if cfg.terrain.kind == "noisy" else None
        self._sphere_planes = cfg.terrain.kind == "noisy" and cfg.terrain.noisy_contact == "planes"
        self.mj_model = model_lib.load_model(cfg.torso_actuation, hfield, sphere_planes=self._sphere_planes)
        if abs(self.mj_model.opt.timestep - cfg.sim_dt_s) > 1e-12:
            raise ValueError(f"EnvConfig.sim_dt_s={cfg.sim_dt_s} differs from the MJCF timestep "
                             f"{self.mj_model.opt.timestep}")
        self.index = model_lib.ModelIndex.of(self.mj_model)
        self._actuated = np.array(model_lib.actuated_joints(cfg.torso_actuation))
        self._max_torque = jnp.asarray(np.asarray(cfg.max_torque_nm)[self._actuated], jnp.float32)
        self.mx = mjx.put_model(self.mj_model, impl="jax")
        self._jnt_range = np.asarray(self.mj_model.jnt_range[2:], np.float32)  # [7, 2], JOINT_NAMES order
        self._sphere_geoms = self.index.foot_geoms.reshape(-1)           # [8], right 4 then left 4
        self._plane_geoms = self.index.sphere_planes.reshape(-1)         # [8] or [0]
        self._legs = jnp.asarray(cfg.leg_lengths_m, jnp.float32)
        if cfg.terrain.kind == "noisy":
            table, _ = terrain_lib.noisy_plane_table(training=True)
            self._terrain_table = jnp.asarray(table, jnp.float32)
            self._default_terrain_id = terrain_lib.terrain_id(cfg.terrain.noisy_realisation, cfg.terrain.noisy_resolution_m)
        else:
            self._terrain_table = None
            self._default_terrain_id = 0
        self._contact_map()

    # ------------------------------------------------------------------ static structure
    def _contact_map(self):
        """Static maps from MJX's contact list to the 8 foot spheres and the 2 feet."""
        # geom ids of MJX's contact list are fixed by the model; one jitted collision pass reads them
        # (an eager mjx.forward takes about a minute on CPU)
        c = jax.jit(mjx.collision)(self.mx, mjx.make_data(self.mx))._impl.contact
        geom = np.asarray(c.geom)
        if np.any(np.asarray(c.dim) != 3) or self.mx.opt.cone != mjx.ConeType.PYRAMIDAL:
            raise ValueError("the contact-force decoding expects condim 3 contacts and the pyramidal cone")
        ground = set(self._plane_geoms.tolist()) if self._sphere_planes else {self.index.floor_geom}
        ncon = geom.shape[0]
        con_sphere = np.zeros((ncon, 8), np.float32)
        for i, (g1, g2) in enumerate(geom):
            other = g2 if g1 in ground else g1
            if not ground & {g1, g2} or other not in self._sphere_geoms:
                raise ValueError(f"unexpected contact pair {(g1, g2)}: only foot spheres may touch the ground")
            con_sphere[i, list(self._sphere_geoms).index(other)] = 1.0
        self._con_sphere = jnp.asarray(con_sphere)
        self._efc_rows = jnp.asarray(np.asarray(c.efc_address)[:, None] + np.arange(4)[None])  # pyramid edges
        self._ncon = ncon

    def with_member_values(self, values: dict) -> "BipedEnv":
        """This environment with the config fields in ``values`` (``config.MEMBER_DATA_FIELDS`` only) set to
        (traced) arrays: one population member's numbers inside a program shared by members."""
        return env_with_member_values(self, values, MEMBER_DATA_FIELDS)

    # ------------------------------------------------------------------ Brax Env properties
    @property
    def observation_size(self) -> int:
        return obs_lib.OBS_SIZE

    @property
    def action_size(self) -> int:
        return int(self._actuated.size)

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.config.ctrl_dt_s

    # ------------------------------------------------------------------ per-environment terrain
    def terrain_profile(self, info):
        """The env's height profile ``[N_SAMPLES]`` (noisy terrain) or None."""
        if self._terrain_table is None:
            return None
        return self._terrain_table[info["terrain_id"]] * info["terrain_amplitude_m"]

    def contact_profile(self, info):
        """The polyline the per-sphere ground planes follow (noisy terrain, ``noisy_contact="planes"``): the
        profile plus the ramp ``x tan(ramp_rad)`` on ``GRID_X_M``. A ramp is linear, so its polyline is the
        ramp plane itself (up to float32 round-off): a flat or ramp trial here has the plane terrain's
        ground, which lets one batch hold flat, ramp and noisy trials."""
        grid_x = jnp.asarray(terrain_lib.GRID_X_M, jnp.float32)
        return self.terrain_profile(info) + grid_x * jnp.tan(info["ramp_rad"])

    def ground_height(self, info, x_m):
        return terrain_lib.ground_height(x_m, info["ramp_rad"], self.terrain_profile(info))

    def model_for(self, info) -> mjx.Model:
        """The MJX model with this environment's terrain (batched leaves under vmap). With the per-sphere
        ground planes, ``with_ground_planes`` poses them before each physics step."""
        m = self.mx
        if self._terrain_table is None:
            quat = terrain_lib.floor_quat(info["ramp_rad"]).astype(m.geom_quat.dtype)
            return m.replace(geom_quat=m.geom_quat.at[self.index.floor_geom].set(quat))
        if self._sphere_planes:
            return m
        data = model_lib.hfield_data_from_profile(self.terrain_profile(info), 2, terrain_lib.HFIELD.offset_m,
                                                  terrain_lib.HFIELD.elevation_m)
        data = data.astype(m.hfield_data.dtype)
        return m.replace(hfield_data=data)

    def with_ground_planes(self, m: mjx.Model, data, profile_m) -> mjx.Model:
        """``m`` with each foot sphere's plane tangent to the profile at the ground point nearest the
        sphere's centre in ``data.geom_xpos`` (the positions of the last kinematics pass)."""
        centre = data.geom_xpos[self._sphere_geoms]                                       # [8, 3]
        px, pz, nx, nz, _ = terrain_lib.nearest_ground_point(profile_m, centre[:, 0], centre[:, 2])
        pos = jnp.stack([px, jnp.zeros_like(px), pz], -1).astype(m.geom_pos.dtype)
        quat = terrain_lib.plane_quat_for_normal(nx, nz).astype(m.geom_quat.dtype)
        return m.replace(geom_pos=m.geom_pos.at[self._plane_geoms].set(pos),
                         geom_quat=m.geom_quat.at[self._plane_geoms].set(quat))

    # ------------------------------------------------------------------ reference
    def command(self, info, time_s):
        return grid.interp_uniform(info["speed_knots_mps"], 0.0, self.config.command.knot_dt_s, time_s)

    def _coefficients(self, speed_mps):
        """The generator's cycle for ``speed_mps``: (re, im, period_s); one network evaluation."""
        return ref_lib.coefficients(self.generator, speed_mps, self._legs)

    def reference_angles(self, speed_mps, phase):
        """The reference's six leg angles (rad, gait order) at a constant ``speed_mps`` and ``phase`` (cycles,
        any shape ``[...]``) -> ``[..., 6]``: what the imitation reward compares the joints with."""
        re, im, _ = self._coefficients(jnp.float32(speed_mps))
        q, _ = fourier.evaluate(re, im, jnp.asarray(phase, jnp.float32))
        return np.asarray(q)

    def advance_reference(self, info):
        """The episode clock one control step on: ``info`` (a new dict) with ``time_s``, ``speed_cmd_mps`` (the
        command at the new time) and ``phase`` (advanced by ``ctrl_dt_s`` / period of that command) updated,
        and the reference there, ``(q_ref_t, q_ref_{t+1}, q_ref_{t+10}, qdot_ref_t)``. The part of the control
        step after the physics that needs no contact data; ``step`` and the parity twins both call it."""
        cfg = self.config
        time_s = info["time_s"] + cfg.ctrl_dt_s
        v_cmd = self.command(info, time_s)
        coeffs = self._coefficients(v_cmd)
        phase = ref_lib.advance_phase(info["phase"], coeffs[2], cfg.ctrl_dt_s)
        return {**info, "time_s": time_s, "speed_cmd_mps": v_cmd, "phase": phase}, self._reference(coeffs, phase)

    def _reference(self, coeffs, phase):
        """(q_ref_t, q_ref_{t+1}, q_ref_{t+10}, qdot_ref_t) at ``phase`` (cycles) from ``_coefficients``."""
        re, im, period = coeffs
        phases = phase + jnp.array([0.0, 1.0, 10.0]) * (self.config.ctrl_dt_s / period)
        q, dq = fourier.evaluate(re[None], im[None], phases)
        return q[0], q[1], q[2], dq[0] / period

    # ------------------------------------------------------------------ reset
    def check_episode_params(self, speed_mps=None, ramp_rad=None, terrain_id=None, terrain_amplitude_m=None):
        """Validate concrete (numpy) per-environment reset arguments before a vmapped reset, which cannot
        raise on traced values. Raises ValueError naming the bad value."""
        if speed_mps is not None and (np.any(np.asarray(speed_mps) < 0) or np.any(np.asarray(speed_mps) > 3)):
            raise ValueError(f"speed_mps {speed_mps} outside [0, 3] m/s")
        if ramp_rad is not None:
            if self.config.terrain.kind == "noisy" and not self._sphere_planes and np.any(np.asarray(ramp_rad) != 0):
                raise ValueError(f"ramp_rad {ramp_rad} must be 0 on terrain='noisy' with noisy_contact='hfield'")
            terrain_lib.check_ramp_deg(np.rad2deg(np.asarray(ramp_rad)), "ramp_rad (in deg)")
        if terrain_id is not None:
            n = 0 if self._terrain_table is None else self._terrain_table.shape[0]
            tid = np.asarray(terrain_id)
            if n == 0 or np.any(tid < 0) or np.any(tid >= n) or not np.issubdtype(tid.dtype, np.integer):
                raise ValueError(f"terrain_id {terrain_id}: expected integers in [0, {n}) (terrain='noisy' only)")
        if terrain_amplitude_m is not None:
            lo, hi = terrain_lib.AMPLITUDE_RANGE_M
            a = np.asarray(terrain_amplitude_m)
            if np.any(a < lo) or np.any(a > hi):
                raise ValueError(f"terrain_amplitude_m {terrain_amplitude_m} outside [{lo}, {hi}] m")

    def initial_phase(self, rng, period_s):
        """RSI phase (cycles): uniform over the cycle, or over the first ``rsi_window_s`` seconds of it;
        0 (right foot strike) with RSI off."""
        cfg = self.config
        window = jnp.asarray(cfg.reset.rsi_window_s, jnp.float32)
        span = jnp.where(window == 0, 1.0, jnp.minimum(window / period_s, 1.0))
        return jnp.where(cfg.reset.rsi, jax.random.uniform(rng, ()) * span, 0.0)

    def _draw_rough(self, k_ramp, ramp_rad):
        """Rough-ground training's draw (``TerrainConfig``): (ramp, terrain row, amplitude) of a rough episode
        with probability ``rough_fraction``, else the plane episode's ``ramp_rad`` at amplitude 0; with
        ``rough_fraction`` 0 the config's default noisy plane and amplitude. Jittable with the fraction and
        range traced (population members). Its keys fold off the ramp's, so the other draws keep their streams."""
        t = self.config.terrain
        k_rough, k_row, k_amp = (jax.random.fold_in(k_ramp, i) for i in (1, 2, 3))
        fraction = jnp.asarray(t.rough_fraction, jnp.float32)
        rough = jax.random.uniform(k_rough, ()) < fraction
        first, stop = terrain_lib.training_terrain_ids()
        row = jax.random.randint(k_row, (), first, stop)
        lo, hi = t.rough_amplitude_range_m
        amp = jax.random.uniform(k_amp, (), minval=lo, maxval=hi)
        plane_amp = jnp.where(fraction > 0, 0.0, t.noisy_amplitude_m)
        return (jnp.where(rough, 0.0, ramp_rad), jnp.where(rough, row, self._default_terrain_id),
                jnp.where(rough, amp, plane_amp))

    def reset(self, rng: jax.Array, speed_mps=None, ramp_rad=None, speed_profile_mps=None, terrain_id=None,
              terrain_amplitude_m=None, phase=None, progress=None) -> State:
        """Start an episode. Unbatched (vmap it); every keyword overrides the config's draw for this env:
        ``speed_mps`` constant command, or ``speed_profile_mps`` ``[command_knots]``; ``ramp_rad`` (plane
        terrain); ``terrain_id`` (row of ``terrain.noisy_plane_table``) and ``terrain_amplitude_m`` (noisy
        terrain); ``phase`` the RSI phase in cycles; ``progress`` the initial training progress."""
        cfg = self.config
        rng, k_speed, k_ramp, k_phase = jax.random.split(rng, 4)
        K = cfg.command.knots
        if speed_profile_mps is not None:
            knots = jnp.asarray(speed_profile_mps, jnp.float32)
            if knots.shape != (K,):
                raise ValueError(f"speed_profile_mps has shape {knots.shape}, expected ({K},) = (command_knots,)")
        else:
            if speed_mps is None:
                lo, hi = cfg.command.speed_range_mps
                speed_mps = jax.random.uniform(k_speed, (), minval=lo, maxval=hi)
            knots = jnp.full((K,), speed_mps, jnp.float32)
        if ramp_rad is None:
            lo, hi = np.deg2rad(cfg.terrain.ramp_range_deg)
            ramp_rad = jax.random.uniform(k_ramp, (), minval=lo, maxval=hi)
        if cfg.terrain.kind == "noisy" and not self._sphere_planes:
            ramp_rad = 0.0  # the height field is not tilted
        if terrain_id is None and terrain_amplitude_m is None and self._sphere_planes:
            ramp_rad, terrain_id, terrain_amplitude_m = self._draw_rough(k_ramp, ramp_rad)
        info = {
            "ramp_rad": jnp.asarray(ramp_rad, jnp.float32),
            "terrain_id": jnp.asarray(self._default_terrain_id if terrain_id is None else terrain_id, jnp.int32),
            "terrain_amplitude_m": jnp.asarray(cfg.terrain.noisy_amplitude_m if terrain_amplitude_m is None
                                               else terrain_amplitude_m, jnp.float32),
            "speed_knots_mps": knots,
        }
        v_cmd = knots[0]
        coeffs = self._coefficients(v_cmd)
        period = coeffs[2]
        phase = self.initial_phase(k_phase, period) if phase is None else phase
        phase = jnp.mod(jnp.asarray(phase, jnp.float32), 1.0)
        q_ref_tuple = self._reference(coeffs, phase)
        q_ref, _, _, qd_ref = q_ref_tuple

        q7 = jnp.concatenate([jnp.zeros(1), q_ref])
        q7 = jnp.clip(q7, self._jnt_range[:, 0] + _RSI_LIMIT_MARGIN_RAD, self._jnt_range[:, 1] - _RSI_LIMIT_MARGIN_RAD)
        qd7 = jnp.concatenate([jnp.zeros(1), qd_ref])
        m = self.model_for(info)
        qpos = jnp.concatenate([jnp.zeros(2), q7]).astype(jnp.float32)
        d0 = mjx.kinematics(m, mjx.make_data(m).replace(qpos=qpos))
        z_low = d0.geom_xpos[self._sphere_geoms, 2] - model_lib.CONTACT_SPHERE_RADIUS_M
        ground = self.ground_height(info, d0.geom_xpos[self._sphere_geoms, 0])
        z_root = cfg.reset.spawn_clearance_m - jnp.min(z_low - ground)
        qpos = qpos.at[model_lib.ROOT_Z].set(z_root)
        vx = v_cmd * jnp.cos(info["ramp_rad"]) if cfg.reset.rsi_root_velocity == "command" else jnp.zeros(())
        vz = v_cmd * jnp.sin(info["ramp_rad"]) if cfg.reset.rsi_root_velocity == "command" else jnp.zeros(())
        qvel = jnp.concatenate([jnp.stack([vx, vz]), qd7]).astype(jnp.float32)
        data = mjx.kinematics(m, mjx.make_data(m).replace(qpos=qpos, qvel=qvel))

        nu = self.action_size
        info.update({
            "rng": rng, "phase": phase, "phase_start": phase, "time_s": jnp.zeros(()),
            "step": jnp.zeros((), jnp.int32),
            "speed_cmd_mps": v_cmd, "progress": jnp.asarray(0.0 if progress is None else progress, jnp.float32),
            "truncation": jnp.zeros(()), "tau_nm": jnp.zeros((nu,)), "action_prev": jnp.zeros((7,)),
            "q_prev": q7, "termination_cause": jnp.zeros((), jnp.int32),
        })
        obs = self.observation(data.qpos, data.qvel, info, q7, q_ref_tuple)
        metrics = {f"reward/{k}": jnp.zeros(()) for k in rew.TERMS}
        metrics.update(self._state_metrics(data, info, speed_mps=jnp.zeros(())))
        metrics.update({"terminated": jnp.zeros(()), "gait_phase": jnp.zeros(()),
                        "force_right_n": jnp.zeros(()), "force_left_n": jnp.zeros(())})
        return State(pipeline_state=data, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                     metrics=metrics, info=info)

    # ------------------------------------------------------------------ step
    def step(self, state: State, action: jax.Array) -> State:
        """One control step with the policy's action ``[-1, 1]^nu`` (scaled by the max torques), held over
        the substeps through the torque filter."""
        action = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
        target = action * self._max_torque
        return self._advance(state, lambda d: target, action)

    def step_feedback(self, state: State, feedback: "LinearFeedback") -> State:
        """One control step under a linear feedback law evaluated at every substep (1 kHz):
        target torque (N m, actuator order) = clip(``bias_nm + gain_q @ q + gain_qd @ qdot``, +-max torque),
        ``q``, ``qdot`` the seven joints (``JOINT_NAMES`` order) of that substep, then the same torque filter as
        ``step``. For model-based controllers (SIMBICON's PD) whose gains a 100 Hz hold would make unstable;
        the observation's previous action is the last substep's target over the max torques."""
        bias = jnp.asarray(feedback.bias_nm, jnp.float32)
        kq = jnp.asarray(feedback.gain_q, jnp.float32)
        kqd = jnp.asarray(feedback.gain_qd, jnp.float32)
        lim = self._max_torque

        def target(d):
            q7, qd7 = d.qpos[model_lib.QPOS_JOINTS], d.qvel[model_lib.QPOS_JOINTS]
            return jnp.clip(bias + kq @ q7 + kqd @ qd7, -lim, lim)

        return self._advance(state, target, None)

    def _advance(self, state: State, target_fn, action) -> State:
        """The control step: ``n_substeps`` physics steps, each with torque ``g target_fn(d) + (1 - g) tau``
        (``d`` the substep's data), then reference, reward, termination and observation. ``action`` (the
        policy's, in [-1, 1]) is what the next observation reports; None = the last target over the max
        torques."""
        cfg = self.config
        data0 = state.pipeline_state
        info = self._restart_info(dict(state.info), data0)
        m = self.model_for(info)
        g = cfg.torque_filter_gain
        x_prev = data0.qpos[model_lib.ROOT_X]
        q_prev = data0.qpos[model_lib.QPOS_JOINTS]

        profile = self.contact_profile(info) if self._sphere_planes else None

        def substep(carry, _):
            d, tau, _ = carry
            target = target_fn(d)
            tau = g * target + (1.0 - g) * tau
            m_now = m if profile is None else self.with_ground_planes(m, d, profile)
            d = mjx.step(m_now, d.replace(ctrl=tau))
            return (d, tau, target), None

        with mjx_solver.patched(cfg.solver.loop, cfg.solver.cholesky, m.opt.iterations, cfg.solver.linesearch):
            (data, tau, last_target), _ = jax.lax.scan(
                substep, (data0, info["tau_nm"], jnp.zeros_like(info["tau_nm"])), None, length=cfg.n_substeps)
        if action is None:
            action = last_target / self._max_torque

        info, q_ref_tuple = self.advance_reference(info)
        v_cmd = info["speed_cmd_mps"]
        q_ref, _, _, qd_ref = q_ref_tuple

        qpos, qvel = data.qpos, data.qvel
        q7, qd7 = qpos[model_lib.QPOS_JOINTS], qvel[model_lib.QPOS_JOINTS]
        x = qpos[model_lib.ROOT_X]
        height = qpos[model_lib.ROOT_Z] - self.ground_height(info, x)
        pitch = qpos[model_lib.QPOS_JOINTS.start]
        speed = (x - x_prev) / cfg.ctrl_dt_s
        force, count = self.foot_contacts(data)
        foot_pos = data.xipos[np.array(self.index.foot_bodies)]                         # [2, 3]
        clearance = foot_pos[:, 2] - self.ground_height(info, foot_pos[:, 0])

        finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel))
        cause = rew.termination_cause(height, pitch, finite, cfg.reward)
        is_term = cause > 0
        terms = rew.terms(q_ref - q7[1:], qd_ref - qd7[1:], height, pitch, force, count, clearance, speed, v_cmd,
                          tau, cfg.reward)
        reward = rew.total(terms, info["progress"], is_term, cfg.reward)
        reward = jnp.where(finite, reward, cfg.reward.termination_reward)

        step_count = info["step"] + 1
        truncation = (step_count >= cfg.episode_steps) & ~is_term
        action7 = jnp.zeros((7,)).at[self._actuated].set(action)
        info.update({"step": step_count, "truncation": truncation.astype(jnp.float32), "tau_nm": tau,
                     "action_prev": action7, "q_prev": q_prev, "termination_cause": cause})
        obs = self.observation(qpos, qvel, info, q_prev, q_ref_tuple)
        obs = jnp.where(finite, obs, 0.0)
        metrics = dict(state.metrics)   # keys a wrapper added stay (Brax's EvalWrapper adds "reward")
        metrics.update({f"reward/{k}": v.astype(jnp.float32) for k, v in terms.items()})
        metrics.update(self._state_metrics(data, info, speed_mps=speed))
        metrics.update({"terminated": is_term.astype(jnp.float32),
                        "gait_phase": rew.gait_phase(force, cfg.reward.contact_force_threshold_n).astype(jnp.float32),
                        "force_right_n": force[0], "force_left_n": force[1]})
        done = (is_term | truncation).astype(jnp.float32)
        return state.replace(pipeline_state=data, obs=obs, reward=reward.astype(jnp.float32), done=done,
                             metrics=metrics, info=info)

    # ------------------------------------------------------------------ helpers
    def _restart_info(self, info, data):
        """``info`` with its per-step entries back at their values after ``reset`` where the physics is at an
        episode's first state (``data.time`` 0). Brax's ``AutoResetWrapper`` puts a finished episode's
        ``pipeline_state`` back to its first state but keeps ``info``: this makes the episode replay from its
        start (same command, ramp, terrain and RSI phase, as that wrapper intends). Elsewhere time 0 occurs only
        right after ``reset``, where this changes nothing."""
        at_start = data.time == 0.0
        start = {"phase": info["phase_start"], "time_s": 0.0, "step": 0, "truncation": 0.0,
                 "speed_cmd_mps": info["speed_knots_mps"][0], "tau_nm": 0.0, "action_prev": 0.0,
                 "q_prev": data.qpos[model_lib.QPOS_JOINTS]}
        for k, v in start.items():
            info[k] = jnp.where(at_start, jnp.asarray(v, info[k].dtype), info[k])
        return info

    def foot_contacts(self, data):
        """(normal force ``[2]`` N, active contact-point count ``[2]``) of the (right, left) foot.
        Normal force of a pyramidal condim-3 contact = the sum of its 4 pyramid-edge forces; a contact point
        (sphere) is active when one of its contacts penetrates (dist < 0)."""
        c = data._impl.contact
        f_con = jnp.sum(data._impl.efc_force[self._efc_rows], axis=-1)                  # [ncon]
        f_sphere = f_con @ self._con_sphere                                                # [8]
        pen = (c.dist < 0).astype(jnp.float32)
        active = (pen @ self._con_sphere) > 0                                              # [8]
        force = f_sphere.reshape(2, 4).sum(axis=1)
        count = active.reshape(2, 4).sum(axis=1).astype(jnp.float32)
        return force, count

    def observation(self, qpos, qvel, info, q_prev, q_ref_tuple):
        """The observation (``observation.OBS_LAYOUT``) of the physics state ``qpos`` / ``qvel`` with ``info``'s
        command, ramp and previous action, ``q_prev`` the seven joints one control step earlier and
        ``q_ref_tuple`` from ``advance_reference``. Public so that a twin simulator can be observed exactly
        as the environment observes itself (``mjx_biped.parity.envloop``)."""
        q_ref, q_ref1, q_ref10, qd_ref = q_ref_tuple
        # the no-reference ablation: same layout, zeros
        keep = lambda x: jnp.where(self.config.reference_in_observation, x, 0.0)
        q_ref, q_ref1, q_ref10, qd_ref = (keep(x) for x in (q_ref, q_ref1, q_ref10, qd_ref))
        q7, qd7 = qpos[model_lib.QPOS_JOINTS], qvel[model_lib.QPOS_JOINTS]
        return obs_lib.build(info["speed_cmd_mps"], info["ramp_rad"], qvel[model_lib.ROOT_X], q_prev, q7,
                             q_ref, q_ref1, q_ref10, info["action_prev"], qd7, qd_ref)

    def _state_metrics(self, data, info, speed_mps):
        x = data.qpos[model_lib.ROOT_X]
        return {"x_m": x, "height_m": data.qpos[model_lib.ROOT_Z] - self.ground_height(info, x),
                "pitch_rad": data.qpos[model_lib.QPOS_JOINTS.start], "speed_mps": jnp.asarray(speed_mps, jnp.float32),
                "speed_cmd_mps": info["speed_cmd_mps"]}
