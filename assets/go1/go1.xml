<!-- go1-trpo's Unitree Go1, written for this project from the published reference numbers
     (link offsets, masses, inertias, joint axes and ranges, torque limits, collision primitive
     sizes) with primitive geoms only. Contact options (cone, impratio, foot condim, friction)
     are set by the environment from the experiment config; see common/src/config.rs. -->
<mujoco model="go1_trpo">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="go1">
      <!-- robot geoms collide with the floor only (contype 0): no self-collision -->
      <geom contype="0" conaffinity="1" condim="1" friction="0.9" margin="0.001" rgba="0.15 0.15 0.17 1"/>
      <!-- passive joint properties of the robot; the PD law acts on top of them -->
      <joint axis="0 1 0" damping="2" armature="0.01" frictionloss="0.2"/>
      <!-- motors take torques from our PD law (Kp, Kd from the config), clipped here -->
      <motor ctrlrange="-23.7 23.7"/>
      <default class="abduction">
        <joint axis="1 0 0" damping="1" range="-0.863 0.863"/>
      </default>
      <default class="thigh">
        <joint range="-0.686 4.501"/>
        <geom type="capsule" size="0.015"/>
      </default>
      <default class="calf">
        <joint range="-2.818 -0.888"/>
        <motor ctrlrange="-35.55 35.55"/>
        <geom type="capsule" size="0.01"/>
      </default>
      <default class="hip_cyl">
        <geom type="cylinder" zaxis="0 1 0"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.023" pos="0 0 -0.213" priority="1" solimp="0.015 1 0.031" condim="3" friction="0.9 0.02 0.01" rgba="0.6 0.6 0.6 1"/>
      </default>
      <default class="trunk">
        <geom rgba="0.75 0.45 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.27" childclass="go1">
      <inertial pos="0.0223 0.002 -0.0005" quat="-0.00342088 0.705204 0.000106698 0.708996" mass="5.204" diaginertia="0.0716565 0.0630105 0.0168101"/>
      <freejoint name="root"/>
      <geom name="trunk_box" class="trunk" type="box" size="0.125 0.04 0.057"/>
      <geom name="trunk_cyl_r" class="trunk" type="cylinder" zaxis="1 0 0" pos="0 -0.04 0" size="0.058 0.125"/>
      <geom name="trunk_cyl_l" class="trunk" type="cylinder" zaxis="1 0 0" pos="0 0.04 0" size="0.058 0.125"/>
      <geom name="head_plate" class="trunk" type="box" pos="0.25 0 0" size="0.005 0.06 0.05"/>
      <geom name="head_r" class="trunk" type="capsule" pos="0.25 -0.06 -0.01" size="0.009 0.035"/>
      <geom name="head_l" class="trunk" type="capsule" pos="0.25 0.06 -0.01" size="0.009 0.035"/>
      <geom name="head_low" class="trunk" type="capsule" zaxis="0 1 0" pos="0.25 0 -0.05" size="0.01 0.06"/>
      <geom name="head_top" class="trunk" type="capsule" zaxis="0 1 0" pos="0.255 0 0.0355" size="0.021 0.052"/>
      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.0049166 0.00762615 -8.865e-05" quat="0.507341 0.514169 0.495027 0.482891" mass="0.68" diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom class="hip_cyl" pos="0 -0.045 0" size="0.046 0.02"/>
        <geom class="hip_cyl" pos="0 -0.065 0" size="0.031 0.02"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" quat="0.65243 -0.0272313 0.0775126 0.753383" mass="1.009" diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="FR_thigh_joint" class="thigh"/>
          <geom class="thigh" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="FR_calf_joint" class="calf"/>
            <geom class="calf" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="FR_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.0049166 -0.00762615 -8.865e-05" quat="0.482891 0.495027 0.514169 0.507341" mass="0.68" diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom class="hip_cyl" pos="0 0.045 0" size="0.046 0.02"/>
        <geom class="hip_cyl" pos="0 0.065 0" size="0.031 0.02"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" quat="0.753383 0.0775126 -0.0272313 0.65243" mass="1.009" diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="FL_thigh_joint" class="thigh"/>
          <geom class="thigh" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="FL_calf_joint" class="calf"/>
            <geom class="calf" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="FL_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.0049166 0.00762615 -8.865e-05" quat="0.495027 0.482891 0.507341 0.514169" mass="0.68" diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom class="hip_cyl" pos="0 -0.045 0" size="0.046 0.02"/>
        <geom class="hip_cyl" pos="0 -0.065 0" size="0.031 0.02"/>
        <geom class="hip_cyl" pos="0 0 0" size="0.046 0.02"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" quat="0.65243 -0.0272313 0.0775126 0.753383" mass="1.009" diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="RR_thigh_joint" class="thigh"/>
          <geom class="thigh" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="RR_calf_joint" class="calf"/>
            <geom class="calf" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="RR_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.0049166 -0.00762615 -8.865e-05" quat="0.514169 0.507341 0.482891 0.495027" mass="0.68" diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom class="hip_cyl" pos="0 0.045 0" size="0.046 0.02"/>
        <geom class="hip_cyl" pos="0 0.065 0" size="0.031 0.02"/>
        <geom class="hip_cyl" pos="0 0 0" size="0.046 0.02"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" quat="0.753383 0.0775126 -0.0272313 0.65243" mass="1.009" diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="RL_thigh_joint" class="thigh"/>
          <geom class="thigh" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="RL_calf_joint" class="calf"/>
            <geom class="calf" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="RL_foot" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <motor name="FR_thigh" joint="FR_thigh_joint" class="thigh"/>
    <motor name="FR_calf" joint="FR_calf_joint" class="calf"/>
    <motor name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <motor name="FL_thigh" joint="FL_thigh_joint" class="thigh"/>
    <motor name="FL_calf" joint="FL_calf_joint" class="calf"/>
    <motor name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <motor name="RR_thigh" joint="RR_thigh_joint" class="thigh"/>
    <motor name="RR_calf" joint="RR_calf_joint" class="calf"/>
    <motor name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <motor name="RL_thigh" joint="RL_thigh_joint" class="thigh"/>
    <motor name="RL_calf" joint="RL_calf_joint" class="calf"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0.27 1 0 0 0 0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8"/>
  </keyframe>
</mujoco>
