<mujoco>
  <!-- Vehicle materials (included by the vehicle files). -->
  <asset>
    <material name="hull" rgba="0.95 0.75 0.1 1" specular="0.4" shininess="0.5"/>
    <material name="fin" rgba="0.15 0.15 0.18 0.95" specular="0.2"/>
    <material name="accent" rgba="0.1 0.1 0.1 1"/>
  </asset>
</mujoco>
