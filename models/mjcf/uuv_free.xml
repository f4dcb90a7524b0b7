<mujoco model="finsim_uuv_free">
  <!-- The same vehicle with six degrees of freedom: three slides along world x, y, z
       (each with its own added mass as armature) and a ball joint for attitude. The
       slides are world-fixed, so the added masses are exact only near level attitude;
       see README.md. Surge keeps the name hull_surge, so finsim.plant.mujoco_vehicle drives both files
       alike. -->
  <include file="uuv_common.xml"/>
  <include file="uuv_materials.xml"/>

  <option timestep="0.002" integrator="implicitfast"/>

  <worldbody>
    <body name="hull" pos="0 0 0" childclass="uuv" gravcomp="1">
      <joint name="hull_surge" type="slide" axis="1 0 0" armature="0.5765" damping="0.05"/>
      <joint name="hull_sway" type="slide" axis="0 1 0" armature="6.077" damping="0.5"/>
      <joint name="hull_heave" type="slide" axis="0 0 1" armature="6.077" damping="0.5"/>
      <!-- armature: pitch/yaw added inertia of the spheroid, kg m^2 (roll gets it too, an
           overestimate: a ball joint has one armature for its three axes). -->
      <joint name="hull_rotation" type="ball" armature="0.0822" damping="0.02"/>
      <include file="uuv_body.xml"/>
    </body>
  </worldbody>

  <sensor>
    <jointpos name="hull_surge_pos" joint="hull_surge"/>
    <jointvel name="hull_surge_vel" joint="hull_surge"/>
    <framepos name="hull_pos" objtype="body" objname="hull"/>
    <framequat name="hull_quat" objtype="body" objname="hull"/>
  </sensor>

  <keyframe>
    <!-- qpos: surge, sway, heave, rotation quaternion (w x y z), then the four fin joints. -->
    <key name="neutral" qpos="0 0 0 1 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
