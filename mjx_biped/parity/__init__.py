"""Cross-check against PyBullet (the paper's simulator): the same biped in MuJoCo C, MJX and PyBullet.

  urdf.py         URDF generated from the compiled MjModel (one source of truth)
  bullet.py       BulletBiped: the PyBullet twin (1 ms, torque control, "world" / "none" torso actuation)
  mujoco_twin.py  MujocoBiped (MuJoCo C, same interface) and the MJX rollouts
  scenarios.py    swings without contact, standing, falling, replay; the PD hold
  compare.py      trajectories, divergence per quantity, contact timing
  envloop.py      closed loop through the environment's observation (EnvMirror) and a scripted policy
  transfer.py     policy-transfer grid (flat / ramps, MJX vs PyBullet)
  plots.py, run.py, __main__.py   report: ``python -m mjx_biped.parity --out DIR``
PyBullet is an optional dependency (the ``parity`` extra); importing this package does not need it.
"""
