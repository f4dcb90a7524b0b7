<mujoco model="finsim_uuv_free_scene">
  <!-- The six-degree-of-freedom vehicle in the same tank. -->
  <include file="uuv_free.xml"/>
  <include file="water.xml"/>
  <include file="target.xml"/>
</mujoco>
