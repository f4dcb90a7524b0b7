<mujoco>
  <!-- Target marker (mocap: finsim.plant.mujoco_vehicle.UUVEnv.set_target_m moves it) and the top view. -->
  <worldbody>
    <camera name="top" mode="fixed" pos="5 0 7" xyaxes="1 0 0 0 1 0" fovy="60"/>
    <body name="target" mocap="true" pos="0 0 0">
      <geom name="target_marker" type="sphere" size="0.03" material="marker"
        contype="0" conaffinity="0" group="1" density="0"/>
      <geom name="target_post" type="cylinder" size="0.004 0.5" pos="0 0 -0.5"
        material="marker" contype="0" conaffinity="0" group="1" density="0"/>
      <site name="target" size="0.01" group="4"/>
    </body>
  </worldbody>
</mujoco>
