"""The biped's MJCF model and the one joint / actuator index map of the project.

Joint order (the authors' order; used for actions, torques, observations ``q`` and ``qdot``):
    0 torso pitch, 1 right hip, 2 right knee, 3 right ankle, 4 left hip, 5 left knee, 6 left ankle.
Sign conventions: see ``mjx_biped.gait.conventions`` (all hinges about -y; hip flexion +, knee flexion -,
ankle dorsiflexion +, torso pitch + = leaning back). The six leg joints, indices 1..6, are the gait order
``GAIT_JOINTS`` of ``mjx_biped.gait.conventions``.

Generalised coordinates (``assets/biped.xml``): ``qpos = [x_torso_m, z_torso_m, torso_pitch, 6 leg joints]``;
``qpos[0:2]`` is the torso's centre of mass in the world frame (x forward, z up; the root joints live in the
torso body, whose origin is its CoM), ``qpos[2:9]`` are the seven joints in ``JOINT_NAMES`` order, and
``qvel`` has the same layout. Torso pitch is relative to the world vertical.

Torso actuation (``TORSO_ACTUATIONS``):
    "world": 7 actuators, the first a torque on the root pitch hinge = a torque on the torso relative to the
             world (an external torque, as in the authors' PyBullet code; the paper's default);
    "none":  6 actuators (the leg joints); the torso is balanced through the hips only.
Terrains: the shipped MJCF has a plane ``floor`` (ramps tilt it through ``geom_quat``, see
``mjx_biped.terrain``); ``load_model(..., hfield=...)`` swaps it for a height field, and
``sphere_planes=True`` adds one plane per foot sphere (``SPHERE_PLANE_PREFIX`` + sphere name) that only its
sphere touches, while the floor stops colliding (it stays for rendering): the environment poses the planes
tangent to the terrain under each sphere (``mjx_biped.terrain.nearest_ground_point``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np

from mjx_biped import ASSETS_DIR

JOINT_NAMES = ("torso", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle")
LEG_JOINTS = slice(1, 7)  # the six gait joints inside a 7-vector
MAX_TORQUE_NM = (500.0, 500.0, 300.0, 150.0, 500.0, 300.0, 150.0)

MODEL_PATH = ASSETS_DIR / "biped.xml"
TORSO_ACTUATIONS = ("world", "none")
TORSO_ACTUATOR_NAME = "torso_world"
ROOT_X, ROOT_Z = 0, 1          # qpos / qvel indices of the root slides
QPOS_JOINTS = slice(2, 9)      # the seven joints (JOINT_NAMES order) inside qpos and qvel
FLOOR_GEOM = "floor"

# Geometry (SIMBICON Bip7); the MJCF is the source, tests check these against it.
THIGH_LENGTH_M = 0.45
SHANK_LENGTH_M = 0.45
SOLE_BELOW_ANKLE_M = 0.04
LEG_LENGTH_M = THIGH_LENGTH_M + SHANK_LENGTH_M + SOLE_BELOW_ANKLE_M  # 0.94, hip joint to sole
TORSO_COM_ABOVE_HIP_M = 0.24
STANDING_TORSO_HEIGHT_M = LEG_LENGTH_M + TORSO_COM_ABOVE_HIP_M      # 1.18, torso CoM, straight legs
CONTACT_SPHERE_RADIUS_M = 0.01
TOTAL_MASS_KG = 90.0

FOOT_BODIES = ("right_foot", "left_foot")  # index 0 right, 1 left everywhere
FOOT_CONTACT_GEOMS = (
    ("right_heel_out", "right_heel_in", "right_toe_out", "right_toe_in"),
    ("left_heel_out", "left_heel_in", "left_toe_out", "left_toe_in"),
)
CONTACTS_PER_FOOT = 4
SPHERE_PLANE_PREFIX = "ground_"


@dataclasses.dataclass(frozen=True)
class HFieldSpec:
    """A height field replacing the floor: ``ncol`` samples along x every ``dx_m`` from ``x_start_m``,
    two rows across y. The field sits ``offset_m`` below z = 0 and MuJoCo scales its data by the elevation
    size ``elevation_m``, so ``hfield_data = (height_m + offset_m) / elevation_m`` (MuJoCo C ignores negative
    elevation data, and skips collisions with geoms above ``elevation_m``); heights must stay within
    ``(-offset_m, elevation_m - offset_m)``."""
    ncol: int
    dx_m: float
    x_start_m: float
    half_width_y_m: float = 0.5
    offset_m: float = 5.0
    elevation_m: float = 10.0
    base_depth_m: float = 0.1

    @property
    def half_length_x_m(self) -> float:
        return 0.5 * (self.ncol - 1) * self.dx_m

    @property
    def centre_x_m(self) -> float:
        return self.x_start_m + self.half_length_x_m


def _check_torso_actuation(torso_actuation: str) -> None:
    if torso_actuation not in TORSO_ACTUATIONS:
        raise ValueError(f"torso_actuation={torso_actuation!r} is not one of {TORSO_ACTUATIONS}")


def build_spec(torso_actuation: str = "world", hfield: HFieldSpec | None = None,
               path: Path | str = MODEL_PATH, ramp_rad: float = 0.0, sphere_planes: bool = False) -> mujoco.MjSpec:
    """The MJCF as an ``MjSpec``, with the torso actuator removed for ``"none"``, the floor plane tilted by
    ``ramp_rad`` (uphill towards +x, see ``mjx_biped.terrain``), or replaced by a height field (all zero
    heights) when ``hfield`` is given; ``sphere_planes`` adds the per-sphere ground planes (module doc).

    Note for MuJoCo C users: poses of world-body geoms are constants of the compiled model; after editing
    ``MjModel.geom_quat`` of the floor, call ``mujoco.mj_setConst`` (or build with ``ramp_rad`` here). MJX
    recomputes them in every ``kinematics`` call, so there ``geom_quat`` can be changed freely."""
    _check_torso_actuation(torso_actuation)
    if not np.isfinite(ramp_rad) or abs(ramp_rad) > np.deg2rad(15.0) + 1e-9:
        raise ValueError(f"ramp_rad={ramp_rad} is outside the supported range [-15, 15] deg")
    if hfield is not None and ramp_rad != 0.0:
        raise ValueError("a height-field terrain cannot be tilted (ramp_rad must be 0)")
    spec = mujoco.MjSpec.from_file(str(path))
    half = -0.5 * float(ramp_rad)  # rotation by -ramp about +y: normal (-sin, 0, cos)
    spec.geom(FLOOR_GEOM).quat = [np.cos(half), 0.0, np.sin(half), 0.0]
    if torso_actuation == "none":
        spec.delete(spec.actuator(TORSO_ACTUATOR_NAME))
    if hfield is not None:
        if hfield.ncol < 2 or not hfield.dx_m > 0:
            raise ValueError(f"hfield needs ncol >= 2 and dx_m > 0, got {hfield}")
        if not hfield.elevation_m > hfield.offset_m > 0:
            raise ValueError(f"hfield needs elevation_m > offset_m > 0, got {hfield}")
        spec.add_hfield(name="terrain", size=[hfield.half_length_x_m, hfield.half_width_y_m, hfield.elevation_m,
                                              hfield.base_depth_m],
                        nrow=2, ncol=hfield.ncol, userdata=[0.0] * (2 * hfield.ncol))
        floor = spec.geom(FLOOR_GEOM)
        floor.type = mujoco.mjtGeom.mjGEOM_HFIELD
        floor.hfieldname = "terrain"
        floor.pos = [hfield.centre_x_m, 0.0, -hfield.offset_m]
        floor.size = [0.0, 0.0, 0.0]
    if sphere_planes:
        _add_sphere_planes(spec)
    return spec


def _add_sphere_planes(spec: mujoco.MjSpec) -> None:
    """One invisible plane per foot sphere with the floor's contact parameters; sphere i and plane i share
    collision bit i (plane contype, sphere conaffinity), so each sphere touches its own plane only."""
    floor = spec.geom(FLOOR_GEOM)
    spheres = [n for side in FOOT_CONTACT_GEOMS for n in side]
    if len(spheres) > 31:
        raise ValueError(f"{len(spheres)} spheres do not fit the 31 collision bits")
    for i, name in enumerate(spheres):
        spec.worldbody.add_geom(
            name=SPHERE_PLANE_PREFIX + name, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
            contype=1 << i, conaffinity=0, condim=floor.condim, friction=floor.friction, solref=floor.solref,
            solimp=floor.solimp, solmix=floor.solmix, priority=floor.priority, margin=floor.margin,
            gap=floor.gap, rgba=[0.0, 0.0, 0.0, 0.0], group=5)
        sphere = spec.geom(name)
        sphere.contype, sphere.conaffinity = 0, 1 << i
    floor.contype = floor.conaffinity = 0


def load_model(torso_actuation: str = "world", hfield: HFieldSpec | None = None,
               path: Path | str = MODEL_PATH, ramp_rad: float = 0.0, sphere_planes: bool = False) -> mujoco.MjModel:
    """Compile the biped (``MjModel``). Height-field heights start at zero: set them with
    ``set_hfield_heights``."""
    m = build_spec(torso_actuation, hfield, path, ramp_rad, sphere_planes).compile()
    if hfield is not None:
        set_hfield_heights(m, np.zeros(hfield.ncol))
    return m


def hfield_offset_m(m: mujoco.MjModel) -> float:
    """How far the height field's zero elevation lies below z = 0 (``HFieldSpec.offset_m``)."""
    return float(-m.geom_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM), 2])


def set_hfield_heights(m: mujoco.MjModel, heights_m) -> None:
    """Write a height profile ``[ncol]`` (metres, along x) into the model's single height field (in place).
    MuJoCo's ``hfield_data`` is row-major ``[nrow, ncol]``; both rows get the same profile."""
    heights_m = np.asarray(heights_m, dtype=np.float64)
    if m.nhfield != 1 or heights_m.shape != (int(m.hfield_ncol[0]),):
        raise ValueError(f"expected one height field and a profile of shape ({int(m.hfield_ncol[0]) if m.nhfield else 0},), "
                         f"got {m.nhfield} height fields and shape {heights_m.shape}")
    offset, elevation = hfield_offset_m(m), float(m.hfield_size[0, 2])
    if heights_m.min() < -offset or heights_m.max() > elevation - offset:
        raise ValueError(f"height profile spans [{heights_m.min():.3f}, {heights_m.max():.3f}] m, outside the "
                         f"field's range [-{offset}, {elevation - offset}] m")
    m.hfield_data[:] = hfield_data_from_profile(heights_m, int(m.hfield_nrow[0]), offset, elevation)


def hfield_data_from_profile(heights_m, nrow: int, offset_m: float, elevation_m: float):
    """The ``hfield_data`` vector (row-major ``[nrow, ncol]``) of a profile ``[..., ncol]``:
    ``(heights + offset) / elevation``, both rows equal. Works on numpy and jnp (batched leading dims)."""
    xp = np if isinstance(heights_m, np.ndarray) else __import__("jax.numpy", fromlist=["tile"])
    return xp.tile((heights_m + offset_m) / elevation_m, (1,) * (heights_m.ndim - 1) + (nrow,))


def actuated_joints(torso_actuation: str) -> tuple[int, ...]:
    """Indices into JOINT_NAMES of the actuated joints, in actuator order."""
    _check_torso_actuation(torso_actuation)
    return tuple(range(7)) if torso_actuation == "world" else tuple(range(1, 7))


@dataclasses.dataclass(frozen=True)
class ModelIndex:
    """Ids resolved by name from a compiled model (numpy ints, usable as static indices)."""
    floor_geom: int
    foot_bodies: tuple[int, int]
    foot_geoms: np.ndarray          # [2, 4] geom ids, row 0 right, row 1 left
    sphere_planes: np.ndarray       # [2, 4] ids of each sphere's ground plane (sphere_planes models), else empty
    torso_body: int
    nu: int

    @classmethod
    def of(cls, m: mujoco.MjModel) -> "ModelIndex":
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        bid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
        jnames = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
        if tuple(jnames[2:]) != JOINT_NAMES or int(m.jnt_qposadr[2]) != QPOS_JOINTS.start:
            raise ValueError(f"model joints {jnames} do not follow JOINT_NAMES {JOINT_NAMES} after the root slides")
        planes = np.array([[gid(SPHERE_PLANE_PREFIX + n) for n in side] for side in FOOT_CONTACT_GEOMS])
        if np.any(planes >= 0) and np.any(planes < 0):
            raise ValueError(f"the model has ground planes for some foot spheres only: {planes.tolist()}")
        return cls(floor_geom=gid(FLOOR_GEOM), foot_bodies=(bid(FOOT_BODIES[0]), bid(FOOT_BODIES[1])),
                   foot_geoms=np.array([[gid(n) for n in side] for side in FOOT_CONTACT_GEOMS]),
                   sphere_planes=planes if np.all(planes >= 0) else np.zeros(0, np.int64),
                   torso_body=bid("torso"), nu=int(m.nu))
