"""Terrains: flat ground, ramps, noisy planes (height fields), and one jittable ``ground_height(x)``.

Conventions: x forward (m), heights z (m) in the world frame; ``ground_height`` is the terrain's z at the
horizontal position x. The robot spawns at x = 0 where every terrain has height 0.

* Plane / ramp (``kind="plane"``): the MJCF's ``floor`` plane through the origin, tilted about the world y axis
  by the ramp angle through ``geom_quat`` (an MJX model field that is batched per environment inside the
  vmapped step, so one batch can hold a different ramp in every environment; everything else - gravity, the
  robot's root joints - stays in the world frame). ``ramp_rad > 0`` is uphill towards +x:
  ``ground_height(x) = x tan(ramp_rad)``. Supported angles: |ramp| <= 15 deg.
* Noisy plane (``kind="noisy"``): the floor becomes a height field of ``N_SAMPLES`` heights every ``DX_M``
  along x (two identical rows across y), starting at ``X_START_M``. Between samples MuJoCo's surface is the
  linear interpolation of the heights (both rows are equal), so ``ground_height`` interpolates linearly too.
  Profile (FACTS: the authors' base plane): a random walk of heights at knots every ``resolution_m`` metres
  (steps ``clip(N(0, 1), -1, 1)`` times the amplitude), a natural cubic spline onto the 5 cm grid, and zero
  height on the flat start ``x <= FLAT_UNTIL_M`` around the spawn point. Realisation ``NP0`` uses seed 0,
  ``NP1`` seed 1 (each resolution its own stream from that seed); the amplitude (noise level, m) scales the
  whole profile, so heights are exactly linear in it. ``TRAINING_REALISATIONS`` (seeds 100-103) are the same
  kind of profile drawn from other seeds, for training on rough ground (``EnvConfig.terrain.rough_fraction``)
  while NP0 / NP1, the evaluation's planes, stay unseen; their rows follow NP0 / NP1's in the environment's
  table, so every NP0 / NP1 row keeps its ``terrain_id``.
  Two contact models for the noisy plane (``EnvConfig.terrain.noisy_contact``):
  - ``"planes"`` (default): the ground is the profile's polyline (the same surface as the height field).
    Every foot sphere gets a plane of its own, and before each physics step that plane is put tangent to the
    polyline at the point nearest the sphere's centre (``nearest_ground_point``): one sphere-plane contact per
    sphere whose distance is the sphere's exact distance to the polyline, the contact MuJoCo makes on the
    flat floor. At amplitude 0 it is the flat floor. The plane poses (``geom_pos`` / ``geom_quat``) are
    batched per environment like the ramp; the sphere positions are those of the previous physics step
    (1 ms old). A ramp may be added to the profile (``BipedEnv.contact_profile``): at amplitude 0 the
    polyline is then the ramp's plane, so flat, ramp and noisy trials can share one batch (the evaluation's
    merged Table-1 rollout).
  - ``"hfield"``: MuJoCo's height-field collision; the per-environment profile is the MJX model field
    ``hfield_data``. MJX tests prisms of a 2 x 2 cell sub-grid per sphere and keeps up to 4 contacts per
    sphere (32 contacts per step against 8), which makes the step 2.3-3.1x dearer on the CPU and the ground
    stiffer than the flat floor (coincident contacts act in parallel).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from scipy.interpolate import CubicSpline

from mjx_biped import grid
from mjx_biped.model import HFieldSpec

MAX_RAMP_DEG = 15.0
TERRAIN_KINDS = ("plane", "noisy")
NOISY_CONTACTS = ("planes", "hfield")

DX_M = 0.05
N_SAMPLES = 1024
X_START_M = -5.0
FLAT_UNTIL_M = 1.0
GRID_X_M = X_START_M + DX_M * np.arange(N_SAMPLES)
HFIELD = HFieldSpec(ncol=N_SAMPLES, dx_m=DX_M, x_start_m=X_START_M)

RESOLUTIONS_M = (0.25, 0.5, 1.0, 2.0)
REALISATIONS = {"NP0": 0, "NP1": 1}                       # the evaluation's noisy planes (Table 1)
TRAINING_REALISATIONS = {"TR0": 100, "TR1": 101, "TR2": 102, "TR3": 103}   # held out from the evaluation
ALL_REALISATIONS = {**REALISATIONS, **TRAINING_REALISATIONS}
AMPLITUDE_RANGE_M = (0.0, 0.20)


def check_ramp_deg(ramp_deg, what: str = "ramp angle") -> None:
    r = np.asarray(ramp_deg, dtype=float)
    if not np.all(np.isfinite(r)) or np.any(np.abs(r) > MAX_RAMP_DEG + 1e-9):
        raise ValueError(f"{what} {ramp_deg} deg is outside the supported range [-{MAX_RAMP_DEG}, {MAX_RAMP_DEG}] deg")


def floor_quat(ramp_rad):
    """``geom_quat`` (w, x, y, z) of the floor plane tilted so that the ground rises by ``tan(ramp_rad)`` per
    metre of +x: a rotation by ``-ramp_rad`` about +y, normal ``(-sin, 0, cos)``. Works on jnp and numpy."""
    half = -0.5 * jnp.asarray(ramp_rad)
    z = jnp.zeros_like(half)
    return jnp.stack([jnp.cos(half), z, jnp.sin(half), z], axis=-1)


def noisy_plane_profile(seed: int, resolution_m: float, amplitude_m: float = 1.0) -> np.ndarray:
    """The noisy-plane height profile ``[N_SAMPLES]`` (m) on ``GRID_X_M``; deterministic in
    ``(seed, resolution_m)`` and exactly proportional to ``amplitude_m``."""
    if resolution_m not in RESOLUTIONS_M and not resolution_m > DX_M:
        raise ValueError(f"resolution_m={resolution_m} must be one of {RESOLUTIONS_M} or > {DX_M} m")
    if not np.isfinite(amplitude_m) or amplitude_m < 0:
        raise ValueError(f"amplitude_m={amplitude_m} must be a finite value >= 0")
    rng = np.random.default_rng([int(seed), int(round(resolution_m * 1000))])
    x_end = GRID_X_M[-1]
    knots_x = np.arange(FLAT_UNTIL_M, x_end + resolution_m, resolution_m)
    steps = np.clip(rng.normal(0.0, 1.0, size=len(knots_x) - 1), -1.0, 1.0)
    knots_h = np.concatenate([[0.0], np.cumsum(steps)])
    # two flat knots before the start keep the spline's slope small where the flat start ends
    kx = np.concatenate([[X_START_M, FLAT_UNTIL_M - resolution_m], knots_x])
    kh = np.concatenate([[0.0, 0.0], knots_h])
    h = CubicSpline(kx, kh, bc_type="natural")(GRID_X_M)
    h[GRID_X_M <= FLAT_UNTIL_M] = 0.0
    return (amplitude_m * h).astype(np.float64)


def noisy_plane_table(training: bool = False) -> tuple[np.ndarray, tuple[tuple[str, float], ...]]:
    """Unit-amplitude profiles of every (realisation, resolution): ``[len(REALISATIONS) * 4, N_SAMPLES]`` and
    the (name, resolution_m) of each row, followed with ``training`` by the ``TRAINING_REALISATIONS``' rows
    (``training_terrain_ids``). Row ``terrain_id(name, resolution_m)``."""
    rows, keys = [], []
    for name, seed in (ALL_REALISATIONS if training else REALISATIONS).items():
        for res in RESOLUTIONS_M:
            rows.append(noisy_plane_profile(seed, res, 1.0))
            keys.append((name, res))
    return np.stack(rows), tuple(keys)


def terrain_id(realisation: str, resolution_m: float) -> int:
    """Row of ``noisy_plane_table`` for a realisation name ("NP0"/"NP1", or a training one) and resolution."""
    if realisation not in ALL_REALISATIONS:
        raise ValueError(f"realisation {realisation!r} is not one of {sorted(ALL_REALISATIONS)}")
    if resolution_m not in RESOLUTIONS_M:
        raise ValueError(f"resolution_m={resolution_m} is not one of {RESOLUTIONS_M}")
    return list(ALL_REALISATIONS).index(realisation) * len(RESOLUTIONS_M) + RESOLUTIONS_M.index(resolution_m)


def training_terrain_ids() -> tuple[int, int]:
    """``[first, last + 1)``: the rows of ``noisy_plane_table(training=True)`` that hold training realisations."""
    first = len(REALISATIONS) * len(RESOLUTIONS_M)
    return first, first + len(TRAINING_REALISATIONS) * len(RESOLUTIONS_M)


def ground_height(x_m, ramp_rad=0.0, profile_m=None):
    """Terrain height (m) at horizontal position ``x_m``: the ramp plane ``x tan(ramp)`` plus, for a noisy
    plane, the linear interpolation of ``profile_m`` on ``GRID_X_M`` (held constant beyond its ends).
    Pure jnp; ``x_m`` any shape, ``ramp_rad`` broadcasts, ``profile_m`` is ``[N_SAMPLES]`` or None."""
    x_m = jnp.asarray(x_m)
    h = x_m * jnp.tan(jnp.asarray(ramp_rad))
    if profile_m is not None:
        h = h + profile_at(profile_m, x_m)
    return h


def profile_at(profile_m, x_m):
    """The linear interpolation of ``profile_m`` (heights on the uniform grid ``GRID_X_M``) at ``x_m`` (any
    shape), held constant beyond the ends: ``jnp.interp(x_m, GRID_X_M, profile_m)`` with no search."""
    return grid.interp_uniform(profile_m, X_START_M, DX_M, x_m)


def nearest_ground_point(profile_m, x_m, z_m):
    """The point of the noisy-plane ground nearest to ``(x_m, z_m)`` (x-z plane; the ground is constant in
    y) and the ground's outward normal there. The ground is the polyline through ``(GRID_X_M, profile_m)``,
    continued by horizontal rays beyond its ends (the surface ``ground_height`` describes).

    Returns ``(px, pz, nx, nz, dist)`` (shapes of ``x_m``): the nearest point, the unit normal pointing out
    of the ground towards the query point (for a point below the surface too), and the signed distance
    ``dist = n . (q - p)`` (< 0 below the surface). Candidates: the three 5 cm segments around ``x_m`` and the
    two end rays, so the result is exact for points within ``DX_M`` of the surface (every point that
    touches it: the foot spheres' radius is 1 cm) and an upper bound farther away. Pure jnp, unbatched
    ``profile_m [N_SAMPLES]``; vmap over environments."""
    x_m, z_m = jnp.asarray(x_m), jnp.asarray(z_m)
    h = jnp.asarray(profile_m)
    n = h.shape[0]
    x0, dx = X_START_M, DX_M
    x_end = x0 + dx * (n - 1)
    k = grid.cell(x_m, x0, dx, n)
    seg = jnp.clip(k[..., None] + jnp.arange(-1, 2), 0, n - 2)                   # [..., 3] segment index
    ax, az = x0 + dx * seg, h[seg]
    bz = h[seg + 1]
    tz = bz - az
    qx, qz = x_m[..., None], z_m[..., None]
    t = jnp.clip(((qx - ax) * dx + (qz - az) * tz) / (dx * dx + tz * tz), 0.0, 1.0)
    cx = jnp.concatenate([ax + t * dx, jnp.stack([jnp.minimum(x_m, x0), jnp.maximum(x_m, x_end)], -1)], -1)
    cz = jnp.concatenate([az + t * tz, jnp.stack([jnp.full_like(z_m, h[0]), jnp.full_like(z_m, h[-1])], -1)], -1)
    d2 = (qx - cx) ** 2 + (qz - cz) ** 2                                           # [..., 5]
    best = jnp.argmin(d2, axis=-1)[..., None]
    px = jnp.take_along_axis(cx, best, -1)[..., 0]
    pz = jnp.take_along_axis(cz, best, -1)[..., 0]
    ex, ez = x_m - px, z_m - pz
    r = jnp.sqrt(ex * ex + ez * ez)
    below = z_m < ground_height(x_m, 0.0, h)
    sign = jnp.where(below, -1.0, 1.0)
    # on the surface (r ~ 0) the normal of the segment under x (horizontal beyond the ends)
    inside = (x_m > x0) & (x_m < x_end)
    sx = jnp.where(inside, -(h[k + 1] - h[k]), 0.0)
    sz = jnp.where(inside, dx, 1.0)
    sl = jnp.sqrt(sx * sx + sz * sz)
    tiny = r < 1e-7
    safe_r = jnp.where(tiny, 1.0, r)
    nx = jnp.where(tiny, sx / sl, sign * ex / safe_r)
    nz = jnp.where(tiny, sz / sl, sign * ez / safe_r)
    return px, pz, nx, nz, sign * r


def plane_quat_for_normal(nx, nz):
    """``geom_quat`` (w, x, y, z) of a plane whose normal is ``(nx, 0, nz)``: a rotation about +y by
    ``atan2(nx, nz)`` (``floor_quat(ramp)`` is the case ``n = (-sin ramp, 0, cos ramp)``)."""
    half = 0.5 * jnp.arctan2(nx, nz)
    z = jnp.zeros_like(half)
    return jnp.stack([jnp.cos(half), z, jnp.sin(half), z], axis=-1)
