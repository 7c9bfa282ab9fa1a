<!--
  Planar (sagittal) 7-link biped, SIMBICON Bip7 masses / inertias / centres of mass (Yin et al. 2007).
  Frames: x forward, z up, y to the robot's left. Every hinge turns about -y, so a positive angle is a
  counter-clockwise rotation seen from the robot's right side: torso pitch > 0 leans back, hip > 0 flexes
  (thigh forward), knee < 0 flexes, ankle > 0 dorsiflexes (toes up). See mjx_biped/gait/conventions.py.
  Root: slide x, slide z, hinge (torso pitch) - all in the torso body, whose origin is the torso's centre of
  mass (0.24 m above the hip joints), so qpos[0:2] is the torso CoM position in the world (x, z).
  Leg: thigh 0.45 m + shank 0.45 m + ankle-to-sole 0.04 m = 0.94 m.
  Only the 8 foot spheres (heel and toe, outer and inner side, radius 1 cm, lowest point on the sole) collide,
  and only with the ground (contype/conaffinity bits: ground 1/2, foot spheres 2/1, everything else 0/0).
  Effective foot-ground friction 0.65 (MuJoCo takes the max of the pair; the ground is given the same 0.65,
  which equals PyBullet's product rule 0.65 x 1.0 of the authors' setup).
  The actuator "torso_world" applies a torque on the root pitch hinge, i.e. on the torso relative to the
  world (an external torque, the authors' model); mjx_biped.model removes it for torso_actuation="none".
-->
<mujoco model="biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" iterations="8" ls_iterations="8" cone="pyramidal" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" friction="0.08 0.005 0.0001" rgba="0.6 0.6 0.7 1"/>
    <joint armature="0" damping="0" limited="true"/>
    <default class="contact">
      <geom type="sphere" size="0.01" contype="2" conaffinity="1" condim="3" friction="0.65 0.005 0.0001" solref="0.01 1"
            rgba="0.9 0.3 0.2 1"/>
    </default>
    <motor ctrllimited="true" gear="1"/>
  </default>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <worldbody>
    <light pos="0 -3 4" dir="0 0.6 -0.8" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2" condim="3"
          friction="0.65 0.005 0.0001"/>
    <body name="torso" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0" limited="false"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false"/>
      <joint name="torso" type="hinge" axis="0 -1 0" range="-1.01 1.01"/>
      <inertial pos="0 0 0" mass="70" diaginertia="1.475 1.475 1.475"/>
      <geom name="torso_vis" type="box" size="0.1 0.05 0.24" rgba="0.5 0.55 0.7 1"/>
      <camera name="side" mode="trackcom" pos="0 -3.5 0" xyaxes="1 0 0 0 0 1"/>

      <body name="right_thigh" pos="0 -0.1 -0.24">
        <joint name="right_hip" type="hinge" axis="0 -1 0" range="-1.57 1.57"/>
        <inertial pos="0 0 -0.225" mass="5" diaginertia="0.0885 0.0885 0.0885"/>
        <geom name="right_thigh_vis" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.035" rgba="0.8 0.4 0.4 1"/>
        <body name="right_shank" pos="0 0 -0.45">
          <joint name="right_knee" type="hinge" axis="0 -1 0" range="-1.57 0.1"/>
          <inertial pos="0 0 -0.225" mass="4" diaginertia="0.0696 0.0696 0.0696"/>
          <geom name="right_shank_vis" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.03" rgba="0.8 0.4 0.4 1"/>
          <body name="right_foot" pos="0 0 -0.45">
            <joint name="right_ankle" type="hinge" axis="0 -1 0" range="-1.57 0.5"/>
            <inertial pos="0.04 0 -0.02" mass="1" diaginertia="0.01 0.01 0.01"/>
            <geom name="right_foot_vis" type="box" pos="0.04 0 -0.02" size="0.09 0.035 0.02" rgba="0.8 0.4 0.4 1"/>
            <geom name="right_heel_out" class="contact" pos="-0.04 -0.03 -0.03"/>
            <geom name="right_heel_in" class="contact" pos="-0.04 0.03 -0.03"/>
            <geom name="right_toe_out" class="contact" pos="0.12 -0.03 -0.03"/>
            <geom name="right_toe_in" class="contact" pos="0.12 0.03 -0.03"/>
          </body>
        </body>
      </body>

      <body name="left_thigh" pos="0 0.1 -0.24">
        <joint name="left_hip" type="hinge" axis="0 -1 0" range="-1.57 1.57"/>
        <inertial pos="0 0 -0.225" mass="5" diaginertia="0.0885 0.0885 0.0885"/>
        <geom name="left_thigh_vis" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.035" rgba="0.4 0.5 0.8 1"/>
        <body name="left_shank" pos="0 0 -0.45">
          <joint name="left_knee" type="hinge" axis="0 -1 0" range="-1.57 0.1"/>
          <inertial pos="0 0 -0.225" mass="4" diaginertia="0.0696 0.0696 0.0696"/>
          <geom name="left_shank_vis" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.03" rgba="0.4 0.5 0.8 1"/>
          <body name="left_foot" pos="0 0 -0.45">
            <joint name="left_ankle" type="hinge" axis="0 -1 0" range="-1.57 0.5"/>
            <inertial pos="0.04 0 -0.02" mass="1" diaginertia="0.01 0.01 0.01"/>
            <geom name="left_foot_vis" type="box" pos="0.04 0 -0.02" size="0.09 0.035 0.02" rgba="0.4 0.5 0.8 1"/>
            <geom name="left_heel_out" class="contact" pos="-0.04 0.03 -0.03"/>
            <geom name="left_heel_in" class="contact" pos="-0.04 -0.03 -0.03"/>
            <geom name="left_toe_out" class="contact" pos="0.12 0.03 -0.03"/>
            <geom name="left_toe_in" class="contact" pos="0.12 -0.03 -0.03"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="torso_world" joint="torso" ctrlrange="-500 500"/>
    <motor name="right_hip" joint="right_hip" ctrlrange="-500 500"/>
    <motor name="right_knee" joint="right_knee" ctrlrange="-300 300"/>
    <motor name="right_ankle" joint="right_ankle" ctrlrange="-150 150"/>
    <motor name="left_hip" joint="left_hip" ctrlrange="-500 500"/>
    <motor name="left_knee" joint="left_knee" ctrlrange="-300 300"/>
    <motor name="left_ankle" joint="left_ankle" ctrlrange="-150 150"/>
  </actuator>

  <keyframe>
    <key name="stand" qpos="0 1.185 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
