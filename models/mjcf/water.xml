<mujoco>
  <!-- The look of the tank shared by the scenes: water colour, fog, lights, floor and
       the offscreen buffer for video (finsim.render). -->
  <statistic center="5 0 -0.3" extent="6"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="120" elevation="-15"/>
    <quality shadowsize="2048"/>
    <map fogstart="1.5" fogend="5" znear="0.01"/>
    <rgba fog="0.04 0.22 0.32 1" haze="0.1 0.3 0.4 1"/>
    <headlight ambient="0.3 0.35 0.4" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="water" type="skybox" builtin="gradient" rgb1="0.12 0.4 0.55"
      rgb2="0.01 0.06 0.12" width="512" height="3072"/>
    <texture name="sand" type="2d" builtin="checker" rgb1="0.52 0.48 0.36"
      rgb2="0.46 0.42 0.31" mark="edge" markrgb="0.35 0.33 0.25" width="300" height="300"/>
    <material name="sand" texture="sand" texuniform="true" texrepeat="0.5 0.5"
      reflectance="0.05"/>
    <material name="marker" rgba="0.9 0.1 0.1 0.9" emission="0.3"/>
  </asset>

  <worldbody>
    <light name="sun" pos="5 0 6" dir="0 0 -1" directional="true" castshadow="true"
      diffuse="0.6 0.65 0.7"/>
    <light name="fill" pos="0 -3 2" dir="0 1 -0.5" diffuse="0.25 0.3 0.3" castshadow="false"/>
    <!-- Tank floor 1 m below the hull axis, 1 m checker squares (course scale). -->
    <geom name="floor" type="plane" size="0 0 0.05" pos="0 0 -1" material="sand"
      contype="0" conaffinity="1"/>
  </worldbody>
</mujoco>
