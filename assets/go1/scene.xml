<!-- The training scene: our Go1 on a flat floor. Timestep, gravity, cone, impratio,
     solver iterations and friction are overridden from the experiment config at load. -->
<mujoco model="go1_trpo_scene">
  <include file="go1.xml"/>
  <option timestep="0.005" gravity="0 0 -9.81" cone="pyramidal" impratio="1" iterations="20"/>
  <statistic center="0 0 0.1" extent="0.8"/>
  <visual>
    <!-- offscreen buffer for `actor render` (frames up to 1280x720) -->
    <global offwidth="1280" offheight="720"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.65 0.8" rgb2="0.1 0.12 0.18" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001"/>
  </worldbody>
</mujoco>
