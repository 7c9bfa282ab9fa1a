"""MP4 videos of one walk: the MJX trajectory (qpos per control step) replayed in MuJoCo C and rendered
offscreen.

The replay is kinematic: each frame sets ``qpos`` of an ``MjModel`` built like the evaluated environment
(same torso actuation; the floor tilted to the ramp through ``geom_quat``, or the height field filled with the
trial's noisy-plane profile) and calls ``mj_forward``; nothing is re-simulated, so the video shows exactly the
evaluated trajectory. Rendering uses ``mujoco.Renderer`` (OpenGL offscreen): set ``MUJOCO_GL=egl`` on a GPU
machine or ``MUJOCO_GL=osmesa`` (Debian/Ubuntu package ``libosmesa6``) on a CPU-only one, before Python
imports mujoco. The camera is the MJCF's ``side`` camera (it tracks the torso) when present.
Frames: every ``frame_every``-th control step (default 4: 25 frames/s of 10 ms steps, real time).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

DEFAULT_SIZE = (480, 640)            # (height, width); the MJCF's offscreen buffer is 640 x 480


def _check_size(height, width, model):
    if height < 16 or width < 16 or height % 2 or width % 2:
        raise ValueError(f"video size {width} x {height} must be even and >= 16 pixels (H.264 needs even sizes)")
    ow, oh = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
    if width > ow or height > oh:
        raise ValueError(f"video size {width} x {height} exceeds the model's offscreen buffer {ow} x {oh} "
                         f"(<visual><global offwidth offheight> in the MJCF)")


def terrain_model(torso_actuation="world", ramp_deg=0.0, plane=None, resolution_m=None, amplitude_m=None):
    """An ``MjModel`` with the evaluated terrain: a ramp of ``ramp_deg`` or, when ``plane`` is given, the
    noisy plane (``plane``, ``resolution_m``, ``amplitude_m``) as in ``mjx_biped.terrain``."""
    from mjx_biped import model as model_lib
    from mjx_biped import terrain as terrain_lib
    if plane is None:
        terrain_lib.check_ramp_deg(ramp_deg)
        # compiled with the tilt: editing geom_quat of a compiled model is ignored by MuJoCo C's kinematics
        # (the floor has geom_sameframe set), so the floor would render flat
        return model_lib.load_model(torso_actuation, ramp_rad=float(np.deg2rad(ramp_deg)))
    m = model_lib.load_model(torso_actuation, terrain_lib.HFIELD)
    seed = terrain_lib.REALISATIONS[plane]
    model_lib.set_hfield_heights(m, terrain_lib.noisy_plane_profile(seed, resolution_m, amplitude_m))
    return m


def render_frames(model, qpos, *, height=DEFAULT_SIZE[0], width=DEFAULT_SIZE[1], frame_every=4,
                  camera="side"):
    """Yield RGB frames ``[height, width, 3]`` uint8 of the trajectory ``qpos [T, nq]``."""
    import mujoco
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must be [T, nq={model.nq}], got {qpos.shape}")
    if not np.all(np.isfinite(qpos)):
        bad = int(np.argmax(~np.all(np.isfinite(qpos), axis=1)))
        qpos = qpos[:max(bad, 1)]
    if frame_every < 1:
        raise ValueError(f"frame_every={frame_every} must be >= 1")
    _check_size(height, width, model)
    data = mujoco.MjData(model)
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) if camera else -1
    renderer = mujoco.Renderer(model, height, width)
    try:
        if cam_id < 0:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = 1
            cam.distance, cam.azimuth, cam.elevation = 3.5, 90.0, -10.0
        else:
            cam = cam_id
        for t in range(0, qpos.shape[0], frame_every):
            data.qpos[:] = qpos[t]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            yield renderer.render().copy()
    finally:
        renderer.close()


def write_mp4(path, frames, fps=25) -> tuple[Path, int]:
    """Write frames (an iterable of equal-size RGB uint8 arrays) as H.264 MP4; returns (path, frame count)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.mp4")
    n = 0
    try:
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary imageio writes MP4 with)
        have_ffmpeg = True
    except ImportError:
        have_ffmpeg = False
    if have_ffmpeg:
        import imageio.v2 as imageio
        with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=1, quality=7,
                                ffmpeg_log_level="error") as w:
            for f in frames:
                w.append_data(np.asarray(f, dtype=np.uint8))
                n += 1
    else:  # machines without imageio-ffmpeg (e.g. the offline GPU image) but with OpenCV: MPEG-4 part 2
        import cv2
        w = None
        try:
            for f in frames:
                f = np.asarray(f, dtype=np.uint8)
                if w is None:
                    w = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (f.shape[1], f.shape[0]))
                w.write(f[:, :, ::-1])
                n += 1
        finally:
            if w is not None:
                w.release()
    if n == 0:
        tmp.unlink(missing_ok=True)
        raise ValueError(f"no frames to write to {path}")
    tmp.replace(path)
    return path, n


def write_walk(path, qpos, *, torso_actuation="world", fps=25, frame_every=4, height=DEFAULT_SIZE[0],
               width=DEFAULT_SIZE[1], **terrain) -> tuple[Path, int]:
    """Render one walk on its terrain (``terrain_model`` keywords) to an MP4."""
    model = terrain_model(torso_actuation, **terrain)
    return write_mp4(path, render_frames(model, qpos, height=height, width=width, frame_every=frame_every), fps)


def gl_backend() -> str | None:
    return os.environ.get("MUJOCO_GL")
