<mujoco model="finsim_uuv_scene">
  <!-- The surge-only vehicle in the tank: water look, lights, cameras, target marker. -->
  <include file="uuv.xml"/>
  <include file="water.xml"/>
  <include file="target.xml"/>
</mujoco>
