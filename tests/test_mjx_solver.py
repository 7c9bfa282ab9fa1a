"""``mjx_biped.mjx_solver``: the fixed-trip solver loop, the unrolled Cholesky solves and the while_loop line search
give MJX's own results."""

from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_biped import model as M
from mjx_biped import mjx_solver
from mjx_biped.env.config import EnvConfig

N_PHYSICS_STEPS = 250


def _rollout(mx, qpos0, torques, loop="while", cholesky="xla", linesearch="scan"):
    def one(qpos, u):
        d = mjx.make_data(mx).replace(qpos=qpos)

        def body(d, u_t):
            d = mjx.step(mx, d.replace(ctrl=u_t))
            return d, (d.qpos, jnp.abs(d.qfrc_constraint).sum())
        return jax.lax.scan(body, d, u)[1]

    with mjx_solver.patched(loop, cholesky, mx.opt.iterations, linesearch):
        return jax.jit(jax.vmap(one)).lower(qpos0, torques).compile()(qpos0, torques)


@pytest.fixture(scope="module")
def contact_rollouts():
    """Three random-torque rollouts from 5 mm above the floor, with each solver variant."""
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
    variants = [("while", "xla", "scan"), ("fixed", "xla", "scan"), ("while", "unrolled", "scan"),
                ("while", "xla", "while")]
    # the four programs compile two at a time (XLA compiles without holding the GIL; ``patched`` is per thread)
    with mjx_solver.patched():
        pass                                         # the stand-ins installed once, before the threads
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = dict(zip(variants, pool.map(lambda v: _rollout(mx, qpos0, torques, *v), variants)))
    assert float(jnp.abs(runs[MJX][1]).max()) > 1.0, "no contact force: the solver was not exercised"
    return runs


MJX = ("while", "xla", "scan")          # MJX's own solver


def _max_dqpos_from_mjx(contact_rollouts, variant, label):
    q_mjx, q_var = contact_rollouts[MJX][0], contact_rollouts[variant][0]
    err = float(jnp.abs(q_var - q_mjx).max())
    print(f"{label}: max |dqpos| = {err:.2e} over {N_PHYSICS_STEPS} steps")
    return err, bool(jnp.all(q_var == q_mjx))


def test_fixed_trip_loop_matches_mjx_while_loop_through_contacts(contact_rollouts):
    err, _ = _max_dqpos_from_mjx(contact_rollouts, ("fixed", "xla", "scan"), "fixed vs while solver loop")
    assert err < 1e-5


def test_while_loop_line_search_matches_mjx_scan_through_contacts(contact_rollouts):
    err, _ = _max_dqpos_from_mjx(contact_rollouts, ("while", "xla", "while"), "while vs scan line search")
    assert err < 1e-5


def test_line_search_loop_is_a_while_loop_only_when_asked():
    def count_up(x):                                  # MJX's calling convention: cond stops at max_iter itself
        return mjx_solver._linesearch_loop(lambda v: v < 5, lambda v: v + 1, x, 8)
    # a fresh function per trace: JAX caches a trace by function, not by the thread-local setting
    with mjx_solver.patched("while", "xla", 8, "while"):
        inside = jax.make_jaxpr(lambda x: count_up(x))(0)
        assert int(jax.jit(lambda x: count_up(x))(0)) == 5
    outside = jax.make_jaxpr(lambda x: count_up(x))(0)
    assert "while[" in str(inside) and "scan[" not in str(inside)
    assert "scan[" in str(outside)
    assert int(jax.jit(lambda x: count_up(x))(0)) == 5


def test_mjx_step_traces_its_line_search_as_asked():
    """The trajectories of the two line-search loops are bit-identical, so check the traced program itself:
    one mjx.step has MJX's solver while_loop and its line-search scan, or two while_loops."""
    mx = mjx.put_model(M.load_model("world"), impl="jax")
    d = mjx.make_data(mx)
    loops = {}
    for ls in mjx_solver.LINESEARCH:
        with mjx_solver.patched("while", "xla", mx.opt.iterations, ls):
            text = str(jax.make_jaxpr(lambda d: mjx.step(mx, d))(d))
        loops[ls] = (text.count("while["), text.count("scan["))
    assert loops == {"scan": (1, 1), "while": (2, 0)}


def test_unrolled_cholesky_matches_mjx_through_contacts(contact_rollouts):
    err, identical = _max_dqpos_from_mjx(contact_rollouts, ("while", "unrolled", "scan"),
                                         "unrolled vs library Cholesky")
    assert err < 1e-3                                  # float32 rounding through 250 contact steps
    assert not identical, "identical to the bit: the unrolled solve was not used"


def test_unrolled_cholesky_solves_random_spd_systems_like_numpy():
    rng = np.random.default_rng()
    a = rng.standard_normal((32, 9, 12))
    h = np.einsum("bij,bkj->bik", a, a) + 0.05 * np.eye(9)
    b = rng.standard_normal((32, 9))
    h32, b32 = jnp.asarray(h, jnp.float32), jnp.asarray(b, jnp.float32)
    ref = np.linalg.solve(h, b[..., None])[..., 0]
    for lower in (True, False):                       # the library's layout: L or L', zeros in the other half
        c, flag = mjx_solver.cho_factor_unrolled(h32, lower)
        low = np.asarray(c) if lower else np.swapaxes(np.asarray(c), -1, -2)
        assert flag is lower
        np.testing.assert_allclose(low, np.linalg.cholesky(h), rtol=0, atol=1e-4 * np.abs(h).max())
        assert np.all(np.triu(low, 1) == 0.0)
        x = np.asarray(mjx_solver.cho_solve_unrolled((c, lower), b32))
        assert np.linalg.norm(x - ref) / np.linalg.norm(ref) < 1e-4
    lib = jax.scipy.linalg.cho_factor(h32)           # interchangeable with the library's factor
    x = np.asarray(mjx_solver.cho_solve_unrolled(lib, b32))
    assert np.linalg.norm(x - ref) / np.linalg.norm(ref) < 1e-4
    with pytest.raises(ValueError, match=r"b of shape \(32, 9, 1\)"):
        mjx_solver.cho_solve_unrolled(lib, b32[..., None])


def test_unrolled_cholesky_of_an_indefinite_matrix_is_nan():
    h = np.eye(4, dtype=np.float32)
    h[2, 2] = -1.0
    low = np.asarray(mjx_solver.cho_factor_unrolled(jnp.asarray(h), lower=True)[0])
    assert np.all(np.isfinite(low[:2, :2])) and np.isnan(low[2, 2])


def test_outside_the_block_the_solver_is_mjx_own():
    with mjx_solver.patched("fixed", "unrolled", 8, "while"):
        pass
    from mujoco.mjx._src import smooth, solver
    for module in (solver, smooth):
        assert isinstance(module.jax, mjx_solver._Proxy)               # installed once
        assert module.jax.numpy is jnp                                  # everything else is jax's own
        assert module.jax.scipy.linalg.solve is jax.scipy.linalg.solve
    assert getattr(mjx_solver._local, "trips", None) is None           # but inactive after the block
    assert getattr(mjx_solver._local, "cholesky", "xla") == "xla"
    assert getattr(mjx_solver._local, "linesearch", "scan") == "scan"
    assert solver._while_loop_scan is mjx_solver._linesearch_loop                   # redirected once ...
    assert mjx_solver._MJX_LINESEARCH_LOOP.__module__ == solver.__name__             # ... to MJX's own by default


def test_bad_values_are_named():
    with pytest.raises(ValueError, match="trips=0"):
        with mjx_solver.patched("fixed", "xla", 0):
            pass
    with pytest.raises(ValueError, match="cholesky='lu'"):
        with mjx_solver.patched("while", "lu"):
            pass
    with pytest.raises(ValueError, match="solver.loop"):
        EnvConfig.build({"solver.loop": "scan"})
    with pytest.raises(ValueError, match="solver.cholesky"):
        EnvConfig.build({"solver.cholesky": "lu"})
    with pytest.raises(ValueError, match="linesearch='bisect'"):
        with mjx_solver.patched("while", "xla", 8, "bisect"):
            pass
    with pytest.raises(ValueError, match="linesearch"):
        EnvConfig.build({"solver.linesearch": "fixed"})
