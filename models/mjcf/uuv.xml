<mujoco model="finsim_uuv">
  <!-- Two-fin flapping-fin UUV, surge only (the paper's plant): the hull slides along
       world x. Every number's source: README.md. -->
  <include file="uuv_common.xml"/>
  <include file="uuv_materials.xml"/>

  <!-- MuJoCo's own fluid model stays off (density/viscosity 0): finsim applies the hull
       drag and the fin loads itself (finsim.plant.mujoco_vehicle), with the coefficients of README.md.
       Gravity is on; every body has gravcomp="1", the buoyancy of a neutrally buoyant
       body whose centre of buoyancy is its centre of mass. -->
  <option timestep="0.002" integrator="implicitfast">
    <!-- Sliding along x the hull can reach nothing: contacts off (about 30 % faster). -->
    <flag contact="disable"/>
  </option>

  <worldbody>
    <body name="hull" pos="0 0 0" childclass="uuv" gravcomp="1">
      <!-- armature: surge added mass of the spheroid, kg; damping: linear hull drag,
           N s/m (the quadratic term is the custom numeric hull_drag_quadratic_n_s2_m2). -->
      <joint name="hull_surge" type="slide" axis="1 0 0" armature="0.5765" damping="0.05"/>
      <include file="uuv_body.xml"/>
    </body>
  </worldbody>

  <sensor>
    <jointpos name="hull_surge_pos" joint="hull_surge"/>
    <jointvel name="hull_surge_vel" joint="hull_surge"/>
  </sensor>

  <keyframe>
    <!-- qpos: hull_surge, stroke_left, pitch_left, stroke_right, pitch_right. -->
    <key name="neutral" qpos="0 0 0 0 0" ctrl="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
