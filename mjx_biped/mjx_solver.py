"""Three optional replacements inside MJX (``mujoco.mjx._src``), all off by default.

``EnvConfig.solver.loop`` — the constraint solver's iteration loop (``solver.solve``):
  "while" (MJX's): a ``jax.lax.while_loop`` of at most ``opt.iterations`` (8 in ``assets/biped.xml``) Newton
  iterations that stops once the cost stops improving. Under ``vmap`` it runs until the last environment has
  converged, and on a GPU XLA reads its predicate back to the host before every iteration.
  "fixed": a ``lax.scan`` of exactly ``opt.iterations`` iterations in which an environment whose loop would have
  stopped keeps its value (``where(cond, body(x), x)``): the iterations the batched ``while_loop`` applies, so
  the same result, with no predicate read back (XLA knows the trip count); it costs the iterations a converged
  batch would have skipped.

``EnvConfig.solver.linesearch`` — the loop of the solver's line search (``solver._linesearch``, at most
``opt.ls_iterations`` = 8 bracket updates per solver iteration, each evaluating three points):
  "scan" (MJX's ``_while_loop_scan``): a ``lax.scan`` of exactly ``ls_iterations`` steps, each a ``lax.cond``
  that skips the update once the search has converged. Under ``vmap`` the ``cond`` becomes a select of both
  branches, so every step computes its three points for every environment, converged or not.
  "while": ``jax.lax.while_loop`` of the same ``cond`` and ``body``: the same updates for every environment
  (a batched ``while_loop`` freezes an environment whose predicate is false), but the batch stops after the
  largest number of steps any environment needs, at the price of one predicate read-back per step on a GPU
  (slower than "scan" where measured: docs/performance.md). Bit-identical trajectories on a CPU.

``EnvConfig.solver.cholesky`` — MJX's dense Cholesky factorisations and solves: the mass matrix (``smooth.factor_m``,
``smooth.solve_m``: once per physics step) and the Newton step's ``H x = g`` (``solver._update_gradient``,
H = M + J' D J: once per solver iteration):
  "xla" (MJX's): ``jax.scipy.linalg.cho_factor`` / ``cho_solve``; on a GPU a batched cuSOLVER ``potrf`` and two
  cuBLAS ``trsm`` calls, each with its own pointer-setup and copy kernels.
  "unrolled": the same factorisation (L L' = A column by column, sums in ascending k) and the two triangular
  solves written out entry by entry for the model's fixed nv (9 here), so that XLA fuses them into a few
  elementwise kernels over the batch. Same interface and factor layout as ``jax.scipy.linalg`` (``qLD`` in
  ``mjx.Data`` is the upper factor either way); equal to the library routine up to float32 rounding (summation
  order); a non-positive pivot gives NaN, as the library does.

Only the ``jax`` name of those two modules and ``solver._while_loop_scan`` are redirected, once, to stand-ins
that look at thread-local settings: with no ``patched`` block active (any other caller, any other thread) every
name is MJX's own. Written against mujoco-mjx 3.17 (``solve`` is the only ``while_loop`` of ``solver.py`` and
``_linesearch`` the only caller of ``_while_loop_scan``; the ``cho_factor`` / ``cho_solve`` calls above are the
only ones on the path of ``mjx.step`` with Euler integration). The settings act while a function is traced:
JAX reuses a function's cached trace whatever the block says, so trace inside the block (``BipedEnv.step``
enters it on every trace).
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
from mjx_biped import _quiet_warp  # noqa: F401  (before mujoco.mjx: silences Warp's probe)
from mujoco.mjx._src import smooth as _smooth
from mujoco.mjx._src import solver as _solver

LOOPS = ("while", "fixed")          # EnvConfig.solver.loop
LINESEARCH = ("scan", "while")      # EnvConfig.solver.linesearch
CHOLESKY = ("xla", "unrolled")      # EnvConfig.solver.cholesky
_local = threading.local()

# jaxlib's CPU LAPACK kernels before 0.11.2 split a large batch over XLA's intra-op thread pool and wait for the
# parts from a thread of that same pool (jax::ParallelBatchMap under jax::CholeskyFactorization): once as many
# batched Cholesky calls run at once as the pool has threads, every thread waits and the program hangs for good
# (docs/performance.md, "CPU hang"). The unrolled solves call no LAPACK kernel. Batches up to this many
# environments per device have not been seen to hang.
CPU_LAPACK_SAFE_BATCH = 320
LAPACK_BATCH_FIXED_IN_JAX = (0, 11, 2)


def lapack_batch_can_hang(backend: str, batch_per_device: int, jax_version: str = jax.__version__) -> bool:
    """Whether MJX's own ("xla") Cholesky solves risk the CPU LAPACK hang above for this batch."""
    version = tuple(int(x) for x in jax_version.split(".")[:3] if x.isdigit())
    return (backend == "cpu" and version < LAPACK_BATCH_FIXED_IN_JAX
            and int(batch_per_device) > CPU_LAPACK_SAFE_BATCH)


def _while_loop(cond_fun, body_fun, init_val):
    trips = getattr(_local, "trips", None)
    if trips is None:
        return jax.lax.while_loop(cond_fun, body_fun, init_val)

    def one(val, _):
        go = cond_fun(val)
        new = body_fun(val)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(go, a, b), new, val), None

    return jax.lax.scan(one, init_val, None, length=trips)[0]


def _linesearch_loop(cond_fun, body_fun, init_val, max_iter):
    """Stands in for ``solver._while_loop_scan`` (MJX's line-search loop); its ``cond_fun`` already stops at
    ``max_iter`` (``ls_iter >= opt.ls_iterations``)."""
    if getattr(_local, "linesearch", "scan") == "while":
        return jax.lax.while_loop(cond_fun, body_fun, init_val)
    return _MJX_LINESEARCH_LOOP(cond_fun, body_fun, init_val, max_iter)


def cholesky_unrolled(a: jax.Array) -> jax.Array:
    """Lower-triangular L with L L' = a for SPD ``a`` of shape [..., n, n] (only the lower triangle of ``a`` is
    read), written out entry by entry (n is static and small)."""
    n = a.shape[-1]
    low = {}
    for j in range(n):
        s = a[..., j, j]
        for k in range(j):
            s = s - low[j, k] * low[j, k]
        low[j, j] = jnp.sqrt(s)
        inv = 1.0 / low[j, j]
        for i in range(j + 1, n):
            s = a[..., i, j]
            for k in range(j):
                s = s - low[i, k] * low[j, k]
            low[i, j] = s * inv
    zero = jnp.zeros_like(a[..., 0, 0])
    return jnp.stack([jnp.stack([low.get((i, j), zero) for j in range(n)], -1) for i in range(n)], -2)


def cho_factor_unrolled(a: jax.Array, lower: bool = False) -> tuple[jax.Array, bool]:
    """``jax.scipy.linalg.cho_factor`` written out: (L, True) or (L', False), zeros in the other triangle."""
    low = cholesky_unrolled(a)
    return (low if lower else jnp.swapaxes(low, -1, -2)), lower


def cho_solve_unrolled(c_and_lower: tuple[jax.Array, bool], b: jax.Array) -> jax.Array:
    """``jax.scipy.linalg.cho_solve`` written out for a vector right-hand side: x with A x = b, where
    ``c_and_lower`` is ``cho_factor``'s (c [..., n, n], lower) and ``b`` is [..., n]; forward then back
    substitution, entry by entry."""
    c, lower = c_and_lower
    if b.shape != c.shape[:-1]:
        raise ValueError(f"cho_solve_unrolled: b of shape {b.shape} for a factor of shape {c.shape}: expected "
                         f"b of shape {c.shape[:-1]} (one vector per matrix)")
    low = c if lower else jnp.swapaxes(c, -1, -2)
    n = low.shape[-1]
    y = []
    for i in range(n):
        s = b[..., i]
        for k in range(i):
            s = s - low[..., i, k] * y[k]
        y.append(s / low[..., i, i])
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s = s - low[..., k, i] * x[k]
        x[i] = s / low[..., i, i]
    return jnp.stack(x, -1)


def _cho_factor(a, lower=False, overwrite_a=False, check_finite=True):
    if getattr(_local, "cholesky", "xla") == "unrolled":
        return cho_factor_unrolled(a, lower)
    return jax.scipy.linalg.cho_factor(a, lower=lower, overwrite_a=overwrite_a, check_finite=check_finite)


def _cho_solve(c_and_lower, b, overwrite_b=False, check_finite=True):
    if getattr(_local, "cholesky", "xla") == "unrolled":
        return cho_solve_unrolled(c_and_lower, b)
    return jax.scipy.linalg.cho_solve(c_and_lower, b, overwrite_b=overwrite_b, check_finite=check_finite)


class _Proxy:
    """Attributes from ``overrides`` first, then from ``target``."""

    def __init__(self, target, **overrides):
        self._target, self._overrides = target, overrides

    def __getattr__(self, name):
        if name in self._overrides:
            return self._overrides[name]
        return getattr(self._target, name)


_MJX_LINESEARCH_LOOP = _solver._while_loop_scan


def _install() -> None:
    if _solver._while_loop_scan is _MJX_LINESEARCH_LOOP:
        _solver._while_loop_scan = _linesearch_loop
    for module in (_solver, _smooth):
        if isinstance(module.jax, _Proxy):
            continue
        if module.jax is not jax:
            raise RuntimeError(f"{module.__name__} no longer imports jax as `jax`; mjx_biped.mjx_solver needs "
                               "updating for this mujoco-mjx version")
        linalg = _Proxy(jax.scipy.linalg, cho_factor=_cho_factor, cho_solve=_cho_solve)
        loops = {"lax": _Proxy(jax.lax, while_loop=_while_loop)} if module is _solver else {}
        module.jax = _Proxy(jax, scipy=_Proxy(jax.scipy, linalg=linalg), **loops)


@contextlib.contextmanager
def patched(loop: str = "while", cholesky: str = "xla", trips: int = 8, linesearch: str = "scan"):
    """While tracing inside this block (this thread only), MJX's solver uses ``loop`` (one of ``LOOPS``; "fixed"
    runs ``trips`` iterations: pass the model's ``opt.iterations``), ``cholesky`` (one of ``CHOLESKY``) and
    ``linesearch`` (one of ``LINESEARCH``)."""
    if loop not in LOOPS:
        raise ValueError(f"solver_loop={loop!r}: expected one of {LOOPS}")
    if cholesky not in CHOLESKY:
        raise ValueError(f"cholesky={cholesky!r}: expected one of {CHOLESKY}")
    if linesearch not in LINESEARCH:
        raise ValueError(f"linesearch={linesearch!r}: expected one of {LINESEARCH}")
    if int(trips) < 1:
        raise ValueError(f"trips={trips} must be >= 1 (the model's opt.iterations)")
    _install()
    before = (getattr(_local, "trips", None), getattr(_local, "cholesky", "xla"),
              getattr(_local, "linesearch", "scan"))
    _local.trips = int(trips) if loop == "fixed" else None
    _local.cholesky = cholesky
    _local.linesearch = linesearch
    try:
        yield
    finally:
        _local.trips, _local.cholesky, _local.linesearch = before
