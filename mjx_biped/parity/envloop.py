"""Closed loop through the walking environment: the same policy driving MJX (``BipedEnv`` itself) and a
MuJoCo-C or PyBullet twin, fed back through the environment's own observation builder.

``EnvMirror`` runs the environment's control step on a twin: action clip and scaling by the max torques,
the per-substep torque filter ``tau = g target + (1 - g) tau_prev`` over ``n_substeps`` 1 ms steps, then the
environment's own post-physics functions on the twin's ``qpos`` / ``qvel``: ``BipedEnv.advance_reference``
(clock, command, phase, reference) and ``BipedEnv.observation``. The episode starts from the environment's own
``reset`` state (RSI pose and spawn height), so every simulator starts identically. Termination uses
``rewards.terminated`` with the env's config.

A policy is any callable ``obs [55] (numpy) -> action [nu] in [-1, 1]``; ``ReferencePD`` is a scripted
stand-in that reads only the observation (no trained policy is needed to exercise the harness).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjx_biped import model as model_lib
from mjx_biped.parity.compare import Trajectory


# ReferencePD gains by joint kind. At the 100 Hz control rate an explicit PD is stable only if
# kd dt / I < 2 and kp dt^2 / I < ~1 with I the joint's smallest effective inertia (free foot about the
# ankle ~0.012 kg m^2, shank + foot about the knee ~0.5, the leg about the hip ~2, the robot about the
# world-torso torque >= 1.5), so the ankle gains are small; the world torso torque is stiff.
REFPD_KP_NM_PER_RAD = {"torso": 2000.0, "hip": 300.0, "knee": 300.0, "ankle": 100.0}
REFPD_KD_NMS_PER_RAD = {"torso": 200.0, "hip": 30.0, "knee": 30.0, "ankle": 1.0}


class ReferencePD:
    """A scripted policy from the observation alone: PD on the gait reference for the leg joints and, with
    the "world" torso actuation, PD of the torso pitch to upright; ``action = clip(tau / max_tau, -1, 1)``.
    It does not walk (it falls within ~0.3 - 2 s); it exercises the closed loop, it is not a result."""

    def __init__(self, env, kp_nm_per_rad=None, kd_nms_per_rad=None):
        from mjx_biped.env import observation as obs_lib
        self._obs = obs_lib
        kind = lambda n: n.split("_")[-1]
        kp = REFPD_KP_NM_PER_RAD if kp_nm_per_rad is None else kp_nm_per_rad
        kd = REFPD_KD_NMS_PER_RAD if kd_nms_per_rad is None else kd_nms_per_rad
        self.kp = np.array([kp[kind(n)] for n in model_lib.JOINT_NAMES])
        self.kd = np.array([kd[kind(n)] for n in model_lib.JOINT_NAMES])
        cfg = env.config
        self.actuated = np.asarray(model_lib.actuated_joints(cfg.torso_actuation))
        self.max_tau = np.asarray(cfg.max_torque_nm)[self.actuated]

    def __call__(self, obs):
        """The action for one observation ``[55]`` (jnp: jittable and vmappable; numpy in, array out)."""
        import jax.numpy as jnp
        o, S = jnp.asarray(obs), self._obs.OBS_SLICES
        q = o[S["q"]] / self._obs.ANGLE_SCALE
        qd = o[S["qdot"]] / self._obs.JOINT_VEL_SCALE
        target = jnp.concatenate([jnp.zeros(1, o.dtype), o[S["q_ref"]] / self._obs.ANGLE_SCALE])
        tau = self.kp * (target - q) - self.kd * qd
        return jnp.clip(tau[self.actuated] / self.max_tau, -1.0, 1.0)


@dataclasses.dataclass
class EnvEpisode:
    """Per control step (100 Hz): the trajectory (qpos / qvel / foot forces after the step, the filtered
    torque of the last substep), the observations, actions, the reference's gait phase after the step
    (cycles), and the step on which it terminated (or None)."""
    traj: Trajectory
    obs: np.ndarray
    actions: np.ndarray
    terminated_step: int | None
    phase: np.ndarray


_POST_CACHE = {}   # id(env) -> (env, jitted post-physics function): one compilation per environment


class EnvMirror:
    """The environment's control step on a twin (``MujocoBiped`` / ``BulletBiped``)."""

    def __init__(self, env, sim):
        cfg = env.config
        if sim.mj_model.nu != env.action_size:
            raise ValueError(f"twin has {sim.mj_model.nu} actuators, the env {env.action_size}")
        if abs(sim.dt_s - cfg.sim_dt_s) > 1e-12:
            raise ValueError(f"twin timestep {sim.dt_s} differs from the env's {cfg.sim_dt_s}")
        self.env, self.sim, self.cfg = env, sim, cfg
        self.actuated = np.asarray(model_lib.actuated_joints(cfg.torso_actuation))
        self.max_tau = np.asarray(cfg.max_torque_nm)[self.actuated]
        entry = _POST_CACHE.get(id(env))
        if entry is None or entry[0] is not env:
            entry = _POST_CACHE[id(env)] = (env, self._make_post())
        self._post = entry[1]

    def reset(self, state):
        """Start from the env's reset ``state`` (brax State); returns the observation (numpy)."""
        self.info = dict(state.info)
        ps = state.pipeline_state
        self.sim.set_state(np.asarray(ps.qpos, float), np.asarray(ps.qvel, float))
        self.tau = np.asarray(self.info["tau_nm"], float)
        return np.asarray(state.obs)

    def _make_post(self):
        """The jitted part of the env's step that follows the physics: phase, reference, info, observation,
        termination (the env's own functions, traced once)."""
        import jax

        from mjx_biped.env import rewards as rew

        env, cfg = self.env, self.cfg

        def post(info, qpos, qvel, q_prev, action7, tau):
            info, ref = env.advance_reference(info)
            info.update({"step": info["step"] + 1, "tau_nm": tau, "action_prev": action7, "q_prev": q_prev})
            obs = env.observation(qpos, qvel, info, q_prev, ref)
            x = qpos[model_lib.ROOT_X]
            height = qpos[model_lib.ROOT_Z] - env.ground_height(info, x)
            return info, obs, rew.terminated(height, qpos[model_lib.QPOS_JOINTS.start], cfg.reward)

        return jax.jit(post)

    def step(self, action):
        """One control step; returns (obs, terminated, filtered torque of the last substep)."""
        import jax.numpy as jnp

        cfg = self.cfg
        action = np.clip(np.asarray(action, float), -1.0, 1.0)
        target = action * self.max_tau
        q_prev = self.sim.state()[0][model_lib.QPOS_JOINTS]
        g = cfg.torque_filter_gain
        for _ in range(cfg.n_substeps):
            self.tau = g * target + (1.0 - g) * self.tau
            self.sim.step(self.tau)
        qpos, qvel = self.sim.state()
        action7 = np.zeros(7)
        action7[self.actuated] = action
        f32 = lambda x: jnp.asarray(x, jnp.float32)
        self.info, obs, term = self._post(self.info, f32(qpos), f32(qvel), f32(q_prev), f32(action7), f32(self.tau))
        return np.asarray(obs), bool(term), self.tau.copy()


def _episode(name, dt, qs, vs, fs, ts, obs, acts, term, phases) -> EnvEpisode:
    qs = np.asarray(qs)
    tr = Trajectory(name, dt * np.arange(1, qs.shape[0] + 1), qs, np.asarray(vs), np.asarray(fs), np.asarray(ts))
    return EnvEpisode(tr, np.asarray(obs), np.asarray(acts), term, np.asarray(phases, float))


def _goal_reached(reset_state, qpos, goal_m) -> bool:
    return goal_m is not None and float(qpos[model_lib.ROOT_X] - reset_state.pipeline_state.qpos[model_lib.ROOT_X]) >= goal_m


def run_twin_episode(env, sim, reset_state, policy, n_steps: int, name: str, stop_on_termination: bool = True,
                     goal_m: float | None = None):
    """The policy on a twin through ``EnvMirror`` from the env's ``reset_state``. ``goal_m``: also stop once
    the torso has travelled that far in x (after the step's termination check)."""
    mirror = EnvMirror(env, sim)
    obs = mirror.reset(reset_state)
    qs, vs, fs, ts, os_, acts, phases, term = [], [], [], [], [], [], [], None
    for k in range(n_steps):
        a = np.asarray(policy(obs))
        obs, done, tau = mirror.step(a)
        q, v = sim.state()
        qs.append(q), vs.append(v), fs.append(sim.foot_forces()), ts.append(tau), os_.append(obs), acts.append(a)
        phases.append(float(mirror.info["phase"]))
        if done and term is None:
            term = k
            if stop_on_termination:
                break
        if _goal_reached(reset_state, q, goal_m):
            break
    return _episode(name, env.config.ctrl_dt_s, qs, vs, fs, ts, os_, acts, term, phases)


def run_mjx_episode(env, reset_state, policy, n_steps: int, stop_on_termination: bool = True, step_fn=None,
                    goal_m: float | None = None):
    """The policy on the MJX environment itself (``env.step``, jitted once unless ``step_fn`` is given);
    ``goal_m`` as in ``run_twin_episode``."""
    import jax
    step = jax.jit(env.step) if step_fn is None else step_fn
    s = reset_state
    obs = np.asarray(s.obs)
    qs, vs, fs, ts, os_, acts, phases, term = [], [], [], [], [], [], [], None
    for k in range(n_steps):
        a = np.asarray(policy(obs), np.float32)
        s = step(s, a)
        obs = np.asarray(s.obs)
        ps = s.pipeline_state
        qs.append(np.asarray(ps.qpos, float)), vs.append(np.asarray(ps.qvel, float))
        fs.append([float(s.metrics["force_right_n"]), float(s.metrics["force_left_n"])])
        ts.append(np.asarray(s.info["tau_nm"], float)), os_.append(obs), acts.append(a)
        phases.append(float(s.info["phase"]))
        if float(s.metrics["terminated"]) > 0 and term is None:
            term = k
            if stop_on_termination:
                break
        if _goal_reached(reset_state, ps.qpos, goal_m):
            break
    return _episode("mjx", env.config.ctrl_dt_s, qs, vs, fs, ts, os_, acts, term, phases)
