"""``mjx_biped.solver_loop``: the fixed-trip solver loop gives MJX's own (while-loop) trajectories."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_biped import model as M
from mjx_biped import solver_loop
from mjx_biped.env.config import EnvConfig

N_PHYSICS_STEPS = 250


def _rollout(mx, qpos0, torques, fixed: bool):
    def one(qpos, u):
        d = mjx.make_data(mx).replace(qpos=qpos)

        def body(d, u_t):
            d = mjx.step(mx, d.replace(ctrl=u_t))
            return d, (d.qpos, jnp.abs(d.qfrc_constraint).sum())
        return jax.lax.scan(body, d, u)[1]

    run = jax.vmap(one)
    if fixed:
        with solver_loop.fixed_trips(mx.opt.iterations):
            return jax.jit(run).lower(qpos0, torques).compile()(qpos0, torques)
    return jax.jit(run)(qpos0, torques)


def test_fixed_trip_loop_matches_mjx_while_loop_through_contacts():
    mc = M.load_model("world")
    mx = mjx.put_model(mc, impl="jax")
    rng = np.random.default_rng(0)
    n = 3
    q7 = np.array([0.05, 0.2, -0.3, 0.1, -0.1, -0.2, 0.1]) + 0.05 * rng.standard_normal((n, 7))
    qpos0 = []
    for q in q7:                                     # lowest foot point 5 mm above the floor
        d = mujoco.MjData(mc)
        d.qpos[:] = np.concatenate([[0.0, 0.0], q])
        mujoco.mj_kinematics(mc, d)
        sph = M.ModelIndex.of(mc).foot_geoms.ravel()
        low = (d.geom_xpos[sph, 2] - M.CONTACT_SPHERE_RADIUS_M).min()
        qpos0.append(np.concatenate([[0.0, 0.005 - low], q]))
    qpos0 = jnp.asarray(np.array(qpos0), jnp.float32)
    torques = jnp.asarray(20.0 * rng.standard_normal((n, N_PHYSICS_STEPS, mc.nu)), jnp.float32)

    q_while, f_while = _rollout(mx, qpos0, torques, fixed=False)
    q_fixed, f_fixed = _rollout(mx, qpos0, torques, fixed=True)
    assert float(jnp.abs(f_while).max()) > 1.0, "no contact force: the solver loop was not exercised"
    err = float(jnp.abs(q_fixed - q_while).max())
    print(f"fixed vs while solver loop: max |dqpos| = {err:.2e} over {N_PHYSICS_STEPS} steps")
    assert err < 1e-5


def test_outside_the_block_the_solver_loop_is_mjx_own():
    with solver_loop.fixed_trips(8):
        pass
    from mujoco.mjx._src import solver as mjx_solver
    assert isinstance(mjx_solver.jax, solver_loop._JaxProxy)          # installed once
    assert getattr(solver_loop._local, "trips", None) is None        # but inactive after the block
    assert mjx_solver.jax.numpy is jnp                                # everything else is jax's own


def test_bad_values_are_named():
    with pytest.raises(ValueError, match="trips=0"):
        with solver_loop.fixed_trips(0):
            pass
    with pytest.raises(ValueError, match="solver_loop"):
        EnvConfig(solver_loop="scan")
