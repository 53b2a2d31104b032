<!-- The rough-terrain scene (`[perturb.terrain]`, ours): our Go1 on a heightfield that the
     environment fills from its seed at every reset (actor/src/env/terrain.rs). The field spans
     x in [-10, 60] m and y in [-10, 10] m on a 0.1 m grid (701 x 201 points); heights run from
     0 to at most z_top = 0.1 m above the plane z = 0. Everything else is scene.xml's. -->
<mujoco model="go1_trpo_scene_rough">
  <include file="go1.xml"/>
  <option timestep="0.005" gravity="0 0 -9.81" cone="pyramidal" impratio="1" iterations="20"/>
  <statistic center="0 0 0.1" extent="0.8"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.65 0.8" rgb2="0.1 0.12 0.18" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="70 20" reflectance="0.1"/>
    <!-- size: x half-width, y half-width, z_top, z_bottom (the base below the plane) -->
    <hfield name="terrain" nrow="201" ncol="701" size="35 10 0.1 0.05"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="hfield" hfield="terrain" pos="25 0 0" material="grid" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001"/>
  </worldbody>
</mujoco>
