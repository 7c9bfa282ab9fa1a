"""The MuJoCo (C) biped with the same small interface as ``bullet.BulletBiped``, and an MJX stepper.

``MujocoBiped.step(tau)``: one ``mj_step`` (1 ms) with ``ctrl = tau`` (actuator order, N m; the MJCF motors
have gear 1). ``foot_forces``: normal contact force per foot (N), summed over the foot's contacts with
``mj_contactForce`` (the pyramidal cone's edge forces converted to the contact frame).
``mjx_rollout``: the same open-loop torque sequence stepped with MJX (``jax.lax.scan``), on whatever device
JAX has, in the dtype JAX runs at (float32 unless ``jax_enable_x64``).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from mjx_biped import model as model_lib


def _geom_id(m, name: str) -> int:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
    if i < 0:
        raise ValueError(f"the model has no geom {name!r}")
    return int(i)


class MujocoBiped:
    def __init__(self, torso_actuation: str = "world", ramp_rad: float = 0.0, mj_model: mujoco.MjModel | None = None):
        m = model_lib.load_model(torso_actuation) if mj_model is None else mj_model
        if ramp_rad:                      # a private copy: the caller's model keeps its flat floor
            m = copy.deepcopy(m)
            from mjx_biped import terrain
            floor = _geom_id(m, model_lib.FLOOR_GEOM)
            m.geom_quat[floor] = np.asarray(terrain.floor_quat(ramp_rad))
            # Two compile-time caches of MuJoCo C that a runtime geom_quat change bypasses (MJX has neither):
            #  * geom_sameframe = 1 (the flat floor is "in its body's frame"): kinematics skips geom_quat, the
            #    floor stays flat;
            #  * the world body's bounding volume (midphase) is the flat plane's: contacts with the tilted
            #    floor are culled until a sphere crosses z = 0 (measured: first contact 4 mm deep).
            m.geom_sameframe[floor] = 0
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
        self.mj_model = m
        self.torso_actuation = torso_actuation
        self.data = mujoco.MjData(m)
        self.dt_s = float(m.opt.timestep)
        self._foot_of_geom = {_geom_id(m, g): side for side in range(2) for g in model_lib.FOOT_CONTACT_GEOMS[side]}
        self._force6 = np.zeros(6)
        self.time_s = 0.0

    def set_state(self, qpos, qvel=None) -> None:
        d = self.data
        mujoco.mj_resetData(self.mj_model, d)
        d.qpos[:] = qpos
        d.qvel[:] = 0.0 if qvel is None else qvel
        mujoco.mj_forward(self.mj_model, d)
        self.time_s = 0.0

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos.copy(), self.data.qvel.copy()

    def step(self, tau_nm) -> None:
        tau_nm = np.asarray(tau_nm, float)
        if tau_nm.shape != (self.mj_model.nu,):
            raise ValueError(f"tau_nm has shape {tau_nm.shape}, expected ({self.mj_model.nu},)")
        self.data.ctrl[:] = tau_nm
        mujoco.mj_step(self.mj_model, self.data)
        self.time_s += self.dt_s

    def foot_forces(self) -> np.ndarray:
        """Normal contact force (N) on the (right, left) foot at the current state (contacts of the last
        step's constraint solve)."""
        out = np.zeros(2)
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            side = self._foot_of_geom.get(int(c.geom1), self._foot_of_geom.get(int(c.geom2)))
            if side is None:
                continue
            mujoco.mj_contactForce(self.mj_model, d, i, self._force6)
            out[side] += self._force6[0]
        return out

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _foot_force_decoder(mj_model: mujoco.MjModel, d0):
    """f(mjx.Data) -> normal force ``[2]`` (N) on the (right, left) foot: the sum of the pyramid-edge forces of
    each foot's contacts (the environment's decoding, ``BipedEnv.foot_contacts``). ``d0``: any MJX data of
    the model (the contact list's layout is static)."""
    import jax.numpy as jnp

    if mj_model.opt.cone != mujoco.mjtCone.mjCONE_PYRAMIDAL or np.any(mj_model.geom_condim[mj_model.geom_contype > 0] != 3):
        raise ValueError("the foot-force decoding expects condim-3 contacts with the pyramidal cone")
    foot_geoms = [[_geom_id(mj_model, g) for g in side] for side in model_lib.FOOT_CONTACT_GEOMS]
    c = d0._impl.contact
    geom = np.asarray(c.geom)
    side_of = np.full(geom.shape[0], -1)
    for i, (g1, g2) in enumerate(geom):
        for side in range(2):
            if g1 in foot_geoms[side] or g2 in foot_geoms[side]:
                side_of[i] = side
    onehot = jnp.asarray(np.stack([side_of == 0, side_of == 1], axis=1).astype(np.float32))   # [ncon, 2]
    rows = jnp.asarray(np.asarray(c.efc_address)[:, None] + np.arange(4)[None])                 # pyramid edges

    def decode(d):
        return jnp.sum(d._impl.efc_force[rows], axis=-1) @ onehot.astype(d.qpos.dtype)
    decode.rows, decode.onehot = rows, onehot
    return decode


def _mjx_start(mj_model, qpos0, qvel0):
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    mx = mjx.put_model(mj_model, impl="jax")
    d0 = mjx.make_data(mx)
    # jitted: an eager mjx.forward costs several times its compilation on a CPU
    d0 = jax.jit(mjx.forward)(mx, d0.replace(qpos=jnp.asarray(qpos0, d0.qpos.dtype),
                                             qvel=jnp.asarray(qvel0, d0.qvel.dtype)))
    return mx, d0, _foot_force_decoder(mj_model, d0)


_JIT_CACHE = {}


def _jitted(kind):
    """One jitted scan per kind, the model an argument: models of the same structure share a compilation."""
    if kind in _JIT_CACHE:
        return _JIT_CACHE[kind]
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    if kind == "open":
        def run(mx, d0, taus, rows, onehot):
            def body(d, tau):
                d = mjx.step(mx, d.replace(ctrl=tau))
                return d, (d.qpos, d.qvel, jnp.sum(d._impl.efc_force[rows], axis=-1) @ onehot)
            return jax.lax.scan(body, d0, taus)[1]
        fn = jax.jit(run)
    else:
        def run(mx, d0, pd, rows, onehot, n_steps):
            def body(d, _):
                tau = jnp.clip(pd["gain"] * (pd["kp"] * (pd["target"] - d.qpos[pd["qadr"]]) - pd["kd"] * d.qvel[pd["dadr"]]),
                               pd["lo"], pd["hi"]).astype(d.qpos.dtype)
                d = mjx.step(mx, d.replace(ctrl=tau))
                return d, (d.qpos, d.qvel, jnp.sum(d._impl.efc_force[rows], axis=-1) @ onehot, tau)
            return jax.lax.scan(body, d0, None, length=n_steps)[1]
        fn = jax.jit(run, static_argnames="n_steps")
    _JIT_CACHE[kind] = fn
    return fn


def mjx_rollout(mj_model: mujoco.MjModel, qpos0, qvel0, torques_nm):
    """Open-loop MJX rollout: ``torques_nm [T, nu]`` applied one per 1 ms step from ``(qpos0, qvel0)``.
    Returns (qpos ``[T, nq]``, qvel ``[T, nv]``, foot normal forces ``[T, 2]``) as float64 numpy arrays, the
    state after each step."""
    import jax.numpy as jnp
    mx, d0, dec = _mjx_start(mj_model, qpos0, qvel0)
    out = _jitted("open")(mx, d0, jnp.asarray(torques_nm, d0.qpos.dtype), dec.rows, dec.onehot.astype(d0.qpos.dtype))
    return tuple(np.asarray(x, np.float64) for x in out)


def mjx_pd_rollout(mj_model: mujoco.MjModel, qpos0, qvel0, pd, n_steps: int):
    """Closed-loop MJX rollout under a ``scenarios.PDHold`` (evaluated from MJX's own state every step).
    Returns (qpos, qvel, foot forces, torques) ``[n_steps, ...]`` as float64 numpy arrays."""
    import jax.numpy as jnp
    mx, d0, dec = _mjx_start(mj_model, qpos0, qvel0)
    dt = d0.qpos.dtype
    params = {"gain": jnp.asarray(pd.gain, dt), "kp": jnp.asarray(pd.kp, dt), "kd": jnp.asarray(pd.kd, dt),
              "target": jnp.asarray(pd.target, dt), "lo": jnp.asarray(pd.lo, dt), "hi": jnp.asarray(pd.hi, dt),
              "qadr": jnp.asarray(pd.qadr), "dadr": jnp.asarray(pd.dadr)}
    out = _jitted("pd")(mx, d0, params, dec.rows, dec.onehot.astype(dt), n_steps=int(n_steps))
    return tuple(np.asarray(x, np.float64) for x in out)
