"""URDF generated from the compiled ``mujoco.MjModel``: one source of truth for the PyBullet twin.

Everything PyBullet needs is read from the compiled model (not re-typed): body placements, masses, centres of
mass and principal inertias (``body_ipos``, ``body_iquat``, ``body_inertia``), joint axes and ranges, and the
colliding geoms (those with a nonzero ``contype`` or ``conaffinity``) with their friction. The floor
(a geom of the world body) is not part of the URDF; ``bullet.py`` makes the ground.

Mapping:
  * The world body becomes the URDF base link ``world`` (massless; load it with ``useFixedBase=True``).
  * A MuJoCo body with k joints becomes a chain of k links: k - 1 massless dummy links ``<body>__<joint>``
    followed by the real link ``<body>`` carrying the body's inertia and geoms. The first joint's origin is
    the body's placement in its parent (``body_pos``, ``body_quat``); the others are at the identity. This is
    exact because MuJoCo applies a body's joints in order, each about its axis in the frame accumulated so
    far, and every joint here sits at the body origin (``jnt_pos = 0``, checked). The biped's planar root
    (slide x, slide z, hinge pitch in the torso body) becomes world -> prismatic -> dummy -> prismatic ->
    dummy -> revolute -> torso, so PyBullet's joint order is MuJoCo's dof order.
  * Hinge -> ``revolute`` (limited) or ``continuous``; slide -> ``prismatic`` with lower > upper when unlimited
    (PyBullet creates a limit constraint only when lower <= upper).
  * Friction: PyBullet has one lateral friction per link; it is the sliding friction of the link's colliding
    geoms (they must agree). Bullet multiplies the two friction coefficients of a contact; MuJoCo takes the
    larger. The ground in ``bullet.py`` has friction 1.0, so a foot's Bullet friction equals its geom's value
    (0.65), which is also MuJoCo's max(0.65, 0.65) with the MJCF floor.
Numbers are written with ``repr`` (17 significant digits), so the URDF carries the float64 values exactly.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

WORLD_LINK = "world"
_EFFORT_UNLIMITED = 1.0e4       # N m or N; PyBullet ignores URDF efforts under TORQUE_CONTROL
_VELOCITY_LIMIT = 1.0e3         # rad/s or m/s (URDF field; not used by PyBullet's torque control)


@dataclasses.dataclass(frozen=True)
class UrdfJoint:
    """One MuJoCo joint as it appears in the URDF: its name, MuJoCo ids and the URDF child link."""
    name: str
    mj_joint: int
    dof: int
    child_link: str
    kind: str           # "revolute" | "continuous" | "prismatic"


@dataclasses.dataclass(frozen=True)
class UrdfModel:
    """The URDF text and the maps back to MuJoCo."""
    text: str
    joints: tuple[UrdfJoint, ...]          # in MuJoCo dof order (= URDF / PyBullet joint order)
    body_links: dict                       # MuJoCo body name -> URDF link carrying its inertia and geoms
    link_friction: dict                    # URDF link -> lateral friction of its colliding geoms

    def write(self, path) -> Path:
        path = Path(path)
        path.write_text(self.text)
        return path


def _f(x) -> str:
    return repr(float(x))


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def quat_to_rpy(q_wxyz) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) of a unit quaternion (w, x, y, z)."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q_wxyz, dtype=np.float64))
    R = R.reshape(3, 3)
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:          # gimbal lock: put everything into roll
        return np.array([np.arctan2(-R[1, 2], R[1, 1]), pitch, 0.0])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _name(m, objtype, i) -> str:
    n = mujoco.mj_id2name(m, objtype, i)
    if not n:
        raise ValueError(f"every {objtype.name} needs a name for the URDF; id {i} has none")
    return n


def _origin(pos, quat) -> str:
    return f'<origin xyz="{_vec(pos)}" rpy="{_vec(quat_to_rpy(quat))}"/>'


def _collision_xml(m, g) -> str:
    t, size = mujoco.mjtGeom(int(m.geom_type[g])), m.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        shape = f'<sphere radius="{_f(size[0])}"/>'
    elif t == mujoco.mjtGeom.mjGEOM_BOX:
        shape = f'<box size="{_vec(2 * size)}"/>'
    elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:       # PyBullet's URDF extension; MuJoCo half-length -> length
        shape = f'<capsule radius="{_f(size[0])}" length="{_f(2 * size[1])}"/>'
    else:
        raise NotImplementedError(f"colliding geom {_name(m, mujoco.mjtObj.mjOBJ_GEOM, g)!r} has type "
                                  f"{t.name}; the URDF writer supports sphere, box, capsule")
    return (f'    <collision name={quoteattr(_name(m, mujoco.mjtObj.mjOBJ_GEOM, g))}>'
            f'{_origin(m.geom_pos[g], m.geom_quat[g])}<geometry>{shape}</geometry></collision>')


def _colliding(m, g) -> bool:
    return bool(m.geom_contype[g] or m.geom_conaffinity[g])


def urdf_from_model(m: mujoco.MjModel, robot_name: str = "biped") -> UrdfModel:
    """The URDF of every body below the world, from the compiled model ``m``."""
    links, joints_xml, joints = [], [], []
    body_links, link_friction = {}, {}
    links.append(f'  <link name="{WORLD_LINK}"/>')
    for b in range(1, m.nbody):
        bname = _name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        parent = m.body_parentid[b]
        parent_link = WORLD_LINK if parent == 0 else body_links[_name(m, mujoco.mjtObj.mjOBJ_BODY, parent)]
        jadr, jnum = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        jids = list(range(jadr, jadr + jnum)) if jnum > 0 else []
        # links of this body: dummies then the real one
        chain = [f"{bname}__{_name(m, mujoco.mjtObj.mjOBJ_JOINT, j)}" for j in jids[:-1]] + [bname]
        for dummy in chain[:-1]:
            links.append(f'  <link name="{dummy}"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>'
                         f'<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>')
        # the real link
        I = m.body_inertia[b]
        body_xml = [f'  <link name="{bname}">',
                    f'    <inertial>{_origin(m.body_ipos[b], m.body_iquat[b])}<mass value="{_f(m.body_mass[b])}"/>'
                    f'<inertia ixx="{_f(I[0])}" ixy="0" ixz="0" iyy="{_f(I[1])}" iyz="0" izz="{_f(I[2])}"/></inertial>']
        frictions = set()
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == b and _colliding(m, g):
                body_xml.append(_collision_xml(m, g))
                frictions.add(float(m.geom_friction[g, 0]))
        if len(frictions) > 1:
            raise ValueError(f"body {bname!r} has colliding geoms with different frictions {sorted(frictions)}; "
                             "PyBullet has one lateral friction per link")
        if frictions:
            mu = frictions.pop()
            link_friction[bname] = mu
            body_xml.append(f'    <contact><lateral_friction value="{_f(mu)}"/><rolling_friction value="0"/>'
                            f'<spinning_friction value="0"/><restitution value="0"/></contact>')
        body_xml.append('  </link>')
        links.append("\n".join(body_xml))
        body_links[bname] = bname
        # joints
        if not jids:   # welded body
            joints_xml.append(f'  <joint name="{bname}__weld" type="fixed"><parent link="{parent_link}"/>'
                              f'<child link="{bname}"/>{_origin(m.body_pos[b], m.body_quat[b])}</joint>')
            continue
        prev = parent_link
        for k, j in enumerate(jids):
            jname = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            if np.any(m.jnt_pos[j] != 0):
                raise NotImplementedError(f"joint {jname!r} has pos {m.jnt_pos[j]}; the URDF writer needs joints "
                                          "at their body's origin")
            jt = mujoco.mjtJoint(int(m.jnt_type[j]))
            if jt not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                raise NotImplementedError(f"joint {jname!r} is {jt.name}; only hinge and slide")
            if m.qpos0[m.jnt_qposadr[j]] != 0:
                raise NotImplementedError(f"joint {jname!r} has ref {m.qpos0[m.jnt_qposadr[j]]}; needs ref 0")
            limited = bool(m.jnt_limited[j])
            lo, hi = m.jnt_range[j]
            if jt == mujoco.mjtJoint.mjJNT_HINGE:
                kind = "revolute" if limited else "continuous"
            else:
                kind = "prismatic"
                if not limited:
                    lo, hi = 1.0, -1.0     # lower > upper: PyBullet adds no limit constraint
            origin = _origin(m.body_pos[b], m.body_quat[b]) if k == 0 else '<origin xyz="0 0 0" rpy="0 0 0"/>'
            limit = (f'<limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(_EFFORT_UNLIMITED)}" '
                     f'velocity="{_f(_VELOCITY_LIMIT)}"/>' if kind != "continuous" else "")
            joints_xml.append(f'  <joint name="{jname}" type="{kind}"><parent link="{prev}"/>'
                              f'<child link="{chain[k]}"/>{origin}<axis xyz="{_vec(m.jnt_axis[j])}"/>{limit}'
                              f'<dynamics damping="0" friction="0"/></joint>')
            joints.append(UrdfJoint(jname, j, int(m.jnt_dofadr[j]), chain[k], kind))
            prev = chain[k]
    dofs = [jt.dof for jt in joints]
    if dofs != list(range(m.nv)):
        raise ValueError(f"URDF joint order gives dofs {dofs}, expected 0..{m.nv - 1}")
    text = "\n".join(['<?xml version="1.0"?>', f'<robot name="{robot_name}">', *links, *joints_xml, '</robot>', ""])
    return UrdfModel(text=text, joints=tuple(joints), body_links=body_links, link_friction=link_friction)
