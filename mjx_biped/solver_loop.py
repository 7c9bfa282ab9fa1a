"""MJX's constraint-solver loop with a fixed trip count (an option of the environment, default off).

``mujoco.mjx`` runs its solver iterations (``opt.iterations``, 8 in ``assets/biped.xml``) in a
``jax.lax.while_loop`` that stops once the cost stops improving. Under ``vmap`` that loop runs until the last
environment of the batch has converged, and on a GPU XLA reads the loop predicate back to the host before
every iteration. ``fixed_trips(n)`` makes the solver's loop a ``lax.scan`` of exactly ``n`` iterations in which
an environment whose loop would have stopped keeps its value (``where(cond, body(x), x)``): the same iterations
as the batched ``while_loop`` applies, so the same result up to floating-point re-association, with no predicate
read back (XLA knows the trip count). It costs the iterations a converged batch would have skipped.

Only the solver module's ``jax`` name is redirected, once, to a proxy whose ``lax.while_loop`` looks at a
thread-local trip count: with no ``fixed_trips`` active (any other caller, any other thread) it is
``jax.lax.while_loop`` itself. Written against mujoco-mjx 3.17 (``mujoco/mjx/_src/solver.py``: ``solve`` is the
module's only ``while_loop``; the line search already uses a scan).
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
from mujoco.mjx._src import solver as _solver

LOOPS = ("while", "fixed")          # EnvConfig.solver_loop: MJX's own loop | fixed_trips
_local = threading.local()


def _while_loop(cond_fun, body_fun, init_val):
    trips = getattr(_local, "trips", None)
    if trips is None:
        return jax.lax.while_loop(cond_fun, body_fun, init_val)

    def one(val, _):
        go = cond_fun(val)
        new = body_fun(val)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(go, a, b), new, val), None

    return jax.lax.scan(one, init_val, None, length=trips)[0]


class _LaxProxy:
    while_loop = staticmethod(_while_loop)

    def __getattr__(self, name):
        return getattr(jax.lax, name)


class _JaxProxy:
    lax = _LaxProxy()

    def __getattr__(self, name):
        return getattr(jax, name)


def _install() -> None:
    if not isinstance(_solver.jax, _JaxProxy):
        if _solver.jax is not jax:
            raise RuntimeError("mujoco.mjx._src.solver no longer imports jax as `jax`; solver_loop needs updating "
                               "for this mujoco-mjx version")
        _solver.jax = _JaxProxy()


@contextlib.contextmanager
def fixed_trips(trips: int):
    """While tracing inside this block (this thread only), MJX's solver loop is a scan of ``trips`` iterations;
    pass the model's ``opt.iterations`` (the loop never runs more)."""
    if int(trips) < 1:
        raise ValueError(f"trips={trips} must be >= 1 (the model's opt.iterations)")
    _install()
    before = getattr(_local, "trips", None)
    _local.trips = int(trips)
    try:
        yield
    finally:
        _local.trips = before


def loop(mode: str, trips: int):
    """The block to trace physics steps in for ``EnvConfig.solver_loop`` = ``mode`` (one of ``LOOPS``):
    ``fixed_trips(trips)`` for "fixed", nothing for "while"."""
    if mode not in LOOPS:
        raise ValueError(f"solver_loop={mode!r}: expected one of {LOOPS}")
    return fixed_trips(trips) if mode == "fixed" else contextlib.nullcontext()
