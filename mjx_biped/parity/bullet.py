"""The PyBullet twin of the biped: the URDF generated from the compiled MJCF, 1 ms steps, torque control.

State and torques use MuJoCo's layout so the twins are interchangeable: ``qpos = qvel layout =
[x_torso_m, z_torso_m, torso_pitch, right hip, knee, ankle, left hip, knee, ankle]`` and the torque vector is
in actuator order (``model.actuated_joints``: 7 with ``torso_actuation="world"``, 6 with ``"none"``).

Set-up choices (each one makes Bullet integrate the same equations as MuJoCo where the models can agree):
  * ``URDF_USE_INERTIA_FROM_FILE`` (otherwise PyBullet derives inertias from the collision shapes), fixed
    world base, no self-collision (MuJoCo's contype bits exclude it too);
  * PyBullet's default velocity motors disabled (``VELOCITY_CONTROL`` with force 0), torques applied with
    ``TORQUE_CONTROL`` before every ``stepSimulation``;
  * the multibody's default linear / angular damping (0.04) set to 0 and the joint-velocity clamp raised:
    MuJoCo has neither;
  * torso actuation "world": the torque acts on the revolute pitch joint between the torso and the
    (translating, non-rotating) root chain, i.e. on the torso relative to the world, the same generalised
    force as MuJoCo's actuator on its root hinge; "none": that joint is left passive.
  * ground: a static plane through the origin, lateral friction 1.0 (Bullet multiplies frictions: foot
    0.65 x 1.0), tilted about y like ``terrain.floor_quat`` for a ramp; or, for a noisy plane
    (``ground_profile_m``: heights on ``terrain.GRID_X_M``), a PyBullet height field whose rows run along x
    at ``terrain.DX_M`` and which is constant across y: its surface is the profile's polyline, the ground
    ``terrain.ground_height`` describes and the environment's per-sphere planes follow. By default with
    Bullet's internal-edge correction (``GEOM_CONCAVE_INTERNAL_EDGE``): without it a sphere rolling over
    the edge between two coplanar triangles gets the edge's normal (measured: normals tilted up to 40 deg
    on a flat height field, and a policy that walks on PyBullet's plane falls on its flat height field).
What is not the same, and is measured by ``compare``: the contact model (Bullet's rigid contacts solved
as an LCP with position-error correction vs MuJoCo's soft convex contacts), the joint-limit model (rigid
vs soft), and the solvers. PyBullet's solver settings stay at its defaults (as the authors ran it).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import mujoco
import numpy as np
import pybullet
from pybullet_utils import bullet_client

from mjx_biped import model as model_lib, terrain as terrain_lib
from mjx_biped.parity.urdf import urdf_from_model

GROUND_FRICTION = 1.0
_MAX_JOINT_VELOCITY = 1.0e4   # rad/s; PyBullet's default clamp is 100
_HFIELD_HALF_WIDTH_M = 0.5    # the noisy ground's height field spans |y| <= this (the feet are within 0.2 m)


def ramp_quat_xyzw(ramp_rad: float) -> tuple[float, float, float, float]:
    """PyBullet (x, y, z, w) quaternion of the ground tilted so it rises by tan(ramp) per metre of +x
    (a rotation by -ramp about +y, as ``terrain.floor_quat``)."""
    h = -0.5 * float(ramp_rad)
    return (0.0, np.sin(h), 0.0, np.cos(h))


def actuator_map(m: mujoco.MjModel):
    """(dof index, gear, ctrlrange ``[nu, 2]``) of each actuator; only direct joint motors are supported."""
    dofs, gears = [], []
    for a in range(m.nu):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        if (m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or m.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED
                or m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_NONE or m.actuator_gainprm[a, 0] != 1.0
                or m.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE):
            raise NotImplementedError(f"actuator {name!r} is not a plain joint motor (gain 1, no bias, no dynamics)")
        dofs.append(int(m.jnt_dofadr[m.actuator_trnid[a, 0]]))
        gears.append(float(m.actuator_gear[a, 0]))
    ctrlrange = np.where(m.actuator_ctrllimited[:, None].astype(bool), m.actuator_ctrlrange,
                         np.array([-np.inf, np.inf]))
    return np.asarray(dofs, int), np.asarray(gears), ctrlrange


class BulletBiped:
    """The biped in a private PyBullet DIRECT server. ``step(tau)`` advances one timestep (1 ms)."""

    def __init__(self, torso_actuation: str = "world", ramp_rad: float = 0.0, mj_model: mujoco.MjModel | None = None,
                 solver_iterations: int | None = None, ground_profile_m=None, hfield_internal_edge: bool = True):
        """``mj_model``: the compiled model to mirror (default: ``model.load_model(torso_actuation)``); any
        variant whose actuators are joint motors works (e.g. ``scenarios.fixed_root_model``).
        ``ground_profile_m``: a noisy plane's heights ``[terrain.N_SAMPLES]`` (m) on ``terrain.GRID_X_M``
        (e.g. ``BipedEnv.terrain_profile``) instead of the plane; ``ramp_rad`` must then be 0.
        ``hfield_internal_edge=False``: Bullet's raw height-field contact (edge normals kept)."""
        self.mj_model = m = model_lib.load_model(torso_actuation) if mj_model is None else mj_model
        self.torso_actuation = torso_actuation
        self.dt_s = float(m.opt.timestep)
        self.urdf = urdf_from_model(m)
        self._act_dof, self._gear, self._ctrlrange = actuator_map(m)
        self.p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        p = self.p
        p.resetSimulation()
        p.setGravity(*m.opt.gravity)
        p.setTimeStep(self.dt_s)
        params = dict(numSubSteps=0)
        if solver_iterations is not None:
            params["numSolverIterations"] = int(solver_iterations)
        p.setPhysicsEngineParameter(**params)
        with tempfile.TemporaryDirectory() as tmp:
            path = self.urdf.write(Path(tmp) / "biped.urdf")
            self.robot = p.loadURDF(str(path), useFixedBase=True,
                                    flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MAINTAIN_LINK_ORDER)
        # joint indices by name, MuJoCo dof order
        names = [p.getJointInfo(self.robot, i)[1].decode() for i in range(p.getNumJoints(self.robot))]
        self.joint_ids = [names.index(j.name) for j in self.urdf.joints]
        self.link_ids = {}   # MuJoCo body name -> PyBullet link index (the link carrying the body)
        for i in range(p.getNumJoints(self.robot)):
            self.link_ids[p.getJointInfo(self.robot, i)[12].decode()] = i
        self.body_link = {b: self.link_ids[l] for b, l in self.urdf.body_links.items()}
        self.foot_links = [self.body_link[b] for b in model_lib.FOOT_BODIES]
        p.changeDynamics(self.robot, -1, linearDamping=0.0, angularDamping=0.0)
        for i in range(p.getNumJoints(self.robot)):
            p.changeDynamics(self.robot, i, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             maxJointVelocity=_MAX_JOINT_VELOCITY)
        for link, mu in self.urdf.link_friction.items():
            p.changeDynamics(self.robot, self.link_ids[link], lateralFriction=mu, rollingFriction=0.0,
                             spinningFriction=0.0, restitution=0.0)
        p.setJointMotorControlArray(self.robot, self.joint_ids, p.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * len(self.joint_ids), forces=[0.0] * len(self.joint_ids))
        if ground_profile_m is None:
            plane = p.createCollisionShape(p.GEOM_PLANE)
            self.ground = p.createMultiBody(0, plane, baseOrientation=ramp_quat_xyzw(ramp_rad))
        else:
            if ramp_rad != 0.0:
                raise ValueError(f"ramp_rad {ramp_rad} must be 0 with a ground_profile_m (noisy plane)")
            self.ground = self._height_field(np.asarray(ground_profile_m, float), hfield_internal_edge)
        p.changeDynamics(self.ground, -1, lateralFriction=GROUND_FRICTION, restitution=0.0,
                         rollingFriction=0.0, spinningFriction=0.0)
        self.time_s = 0.0

    def _height_field(self, profile_m: np.ndarray, internal_edge: bool) -> int:
        """A static height-field body whose surface is ``z = profile(x)`` (linear between samples) for
        |y| <= ``_HFIELD_HALF_WIDTH_M``. PyBullet lays row i of the data at local
        x = (i - (rows - 1) / 2) dx and centres the heights on (min + max) / 2, so the body is placed at
        the grid's centre x and that mid height."""
        if profile_m.shape != (terrain_lib.N_SAMPLES,) or not np.all(np.isfinite(profile_m)):
            raise ValueError(f"ground_profile_m has shape {profile_m.shape} (or non-finite values), expected "
                             f"finite heights [{terrain_lib.N_SAMPLES}] on terrain.GRID_X_M")
        rows, cols = terrain_lib.N_SAMPLES, 3
        data = np.tile(profile_m, cols)                       # index i + j * rows: i along x, j along y
        shape = self.p.createCollisionShape(
            self.p.GEOM_HEIGHTFIELD, meshScale=[terrain_lib.DX_M, _HFIELD_HALF_WIDTH_M, 1.0],
            heightfieldData=data.tolist(), numHeightfieldRows=rows, numHeightfieldColumns=cols,
            flags=self.p.GEOM_CONCAVE_INTERNAL_EDGE if internal_edge else 0)
        centre_x = terrain_lib.X_START_M + 0.5 * (rows - 1) * terrain_lib.DX_M
        centre_z = 0.5 * (profile_m.min() + profile_m.max())
        return self.p.createMultiBody(0, shape, basePosition=[centre_x, 0.0, centre_z])

    def ground_height(self, x_m: float) -> float:
        """The ground's z (m) under ``x_m`` at y = 0, by a vertical ray (the surface Bullet collides with)."""
        hit = self.p.rayTest([float(x_m), 0.0, 10.0], [float(x_m), 0.0, -10.0])[0]
        if hit[0] != self.ground:
            raise ValueError(f"no ground under x = {x_m} m")
        return float(hit[3][2])

    # ------------------------------------------------------------------ state
    def set_state(self, qpos, qvel=None) -> None:
        qpos = np.asarray(qpos, float)
        qvel = np.zeros_like(qpos) if qvel is None else np.asarray(qvel, float)
        if self.mj_model.nq != self.mj_model.nv:
            raise NotImplementedError("only hinge and slide joints (nq == nv)")
        if qpos.shape != (self.mj_model.nq,) or qvel.shape != (self.mj_model.nv,):
            raise ValueError(f"qpos / qvel shapes {qpos.shape} / {qvel.shape}, expected ({self.mj_model.nq},)")
        for k, j in enumerate(self.joint_ids):
            self.p.resetJointState(self.robot, j, float(qpos[k]), float(qvel[k]))
        self.time_s = 0.0

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.p.getJointStates(self.robot, self.joint_ids)
        return np.array([x[0] for x in s]), np.array([x[1] for x in s])

    # ------------------------------------------------------------------ dynamics
    def step(self, tau_nm) -> None:
        """Apply the actuator controls ``tau_nm`` (actuator order, N m) for one timestep and step. Like
        MuJoCo, controls are clamped to the actuators' ``ctrlrange`` and multiplied by the gear."""
        tau_nm = np.asarray(tau_nm, float)
        if tau_nm.shape != (self._act_dof.size,):
            raise ValueError(f"tau_nm has shape {tau_nm.shape}, expected ({self._act_dof.size},)")
        ids = [self.joint_ids[d] for d in self._act_dof]
        forces = self._gear * np.clip(tau_nm, self._ctrlrange[:, 0], self._ctrlrange[:, 1])   # as MuJoCo does
        self.p.setJointMotorControlArray(self.robot, ids, self.p.TORQUE_CONTROL, forces=forces.tolist())
        self.p.stepSimulation()
        self.time_s += self.dt_s

    def foot_forces(self) -> np.ndarray:
        """Normal contact force (N) on the (right, left) foot from the last step."""
        out = np.zeros(2)
        for c in self.p.getContactPoints(bodyA=self.robot, bodyB=self.ground):
            if c[3] in self.foot_links:
                out[self.foot_links.index(c[3])] += c[9]
        return out

    def mass_matrix(self, qpos) -> np.ndarray:
        return np.asarray(self.p.calculateMassMatrix(self.robot, [float(x) for x in qpos]))

    def bias_forces(self, qpos, qvel) -> np.ndarray:
        """Inverse dynamics at zero acceleration: Coriolis, centrifugal and gravity forces (N, N m)."""
        z = [0.0] * len(qpos)
        return np.asarray(self.p.calculateInverseDynamics(self.robot, [float(x) for x in qpos],
                                                          [float(x) for x in qvel], z))

    def body_positions(self, qpos) -> dict:
        """World positions (m) of each MuJoCo body's frame origin and centre of mass at ``qpos``:
        {body: (frame_xyz, com_xyz)}. Sets the state (zero velocity)."""
        self.set_state(qpos)
        out = {}
        for b, i in self.body_link.items():
            s = self.p.getLinkState(self.robot, i, computeForwardKinematics=True)
            out[b] = (np.asarray(s[4]), np.asarray(s[0]))
        return out

    def close(self) -> None:
        if self.p is not None:
            self.p.disconnect()
            self.p = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
