<mujoco model="finsim_tank_rig">
  <!-- The virtual test tank: the hull clamped to the world through a six-axis load cell
       at its centre, fins free to flap. Gravity is off: the vehicle is neutrally buoyant
       and the load cell is tared, so it reads only what the fins and the applied loads
       do. The load cell reads the force the world exerts on the clamped hull, in the
       hull frame: a thrust T along +x reads force x = -T. -->
  <include file="uuv_common.xml"/>
  <include file="uuv_materials.xml"/>
  <include file="water.xml"/>

  <option timestep="0.002" integrator="implicitfast" gravity="0 0 0"/>

  <worldbody>
    <camera name="rig" mode="fixed" pos="0.6 -0.9 0.4" xyaxes="0.83 0.55 0 -0.2 0.3 0.93"/>
    <geom name="sting" type="cylinder" size="0.01 0.5" pos="0 0 0.56" rgba="0.6 0.6 0.65 1"
      contype="0" conaffinity="0" group="1"/>
    <body name="hull" pos="0 0 0" childclass="uuv">
      <site name="load_cell" pos="0 0 0"/>
      <include file="uuv_body.xml"/>
    </body>
  </worldbody>

  <sensor>
    <force name="load_cell_force" site="load_cell"/>
    <torque name="load_cell_torque" site="load_cell"/>
  </sensor>

  <keyframe>
    <!-- qpos: stroke_left, pitch_left, stroke_right, pitch_right. -->
    <key name="neutral" qpos="0 0 0 0" ctrl="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
