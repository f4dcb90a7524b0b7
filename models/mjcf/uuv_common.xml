<mujoco>
  <!-- Shared by uuv.xml, uuv_free.xml and tank_rig.xml: compiler, default classes,
       fin and thrust actuators, fin sensors, vehicle constants. Sources in README.md. -->
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="uuv">
      <site group="4" size="0.01" rgba="1 0.3 0.1 1"/>
      <default class="visual">
        <!-- Visual geoms carry no mass and never collide. -->
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <!-- Mass-defining geoms: density of water (kg/m^3), so every body weighs what it
             displaces (neutral buoyancy); they collide only with the tank floor. -->
        <geom group="3" contype="1" conaffinity="0" density="1000"/>
      </default>
      <default class="fin">
        <!-- armature: reflected rotor inertia of the fin servo, kg m^2 (a guess). -->
        <joint type="hinge" armature="0.001" damping="0" range="-1.5708 1.5708"/>
        <!-- ctrlrange +-80 deg = the motor model's table (finsim.motor). kv from
             dampratio 1 (critical damping at the neutral pose); kp = I_joint w^2 with
             w = 2 pi 25 rad/s (25 Hz servo bandwidth), see README.md. -->
        <position ctrlrange="-1.3963 1.3963" dampratio="1"/>
        <default class="stroke">
          <position kp="31.0"/>
        </default>
        <default class="pitch">
          <position kp="25.1"/>
        </default>
      </default>
      <default class="thrust">
        <!-- Force along the site's x axis (hull x), N per unit ctrl; +-10 N is far above
             any fin load of the gait space (peaks are a few N). -->
        <motor gear="1 0 0 0 0 0" ctrlrange="-10 10"/>
      </default>
    </default>
  </default>

  <custom>
    <!-- Vehicle constants finsim.plant.mujoco_vehicle reads by name (units in the names). -->
    <numeric name="water_density_kg_m3" data="1000"/>
    <numeric name="hull_drag_quadratic_n_s2_m2" data="1.767"/>
  </custom>

  <actuator>
    <position name="stroke_left" class="stroke" joint="stroke_left"/>
    <position name="pitch_left" class="pitch" joint="pitch_left"/>
    <position name="stroke_right" class="stroke" joint="stroke_right"/>
    <position name="pitch_right" class="pitch" joint="pitch_right"/>
    <motor name="thrust_left" class="thrust" site="thrust_left"/>
    <motor name="thrust_right" class="thrust" site="thrust_right"/>
  </actuator>

  <sensor>
    <jointpos name="stroke_left_pos" joint="stroke_left"/>
    <jointpos name="pitch_left_pos" joint="pitch_left"/>
    <jointpos name="stroke_right_pos" joint="stroke_right"/>
    <jointpos name="pitch_right_pos" joint="pitch_right"/>
    <actuatorfrc name="thrust_left_force" actuator="thrust_left"/>
    <actuatorfrc name="thrust_right_force" actuator="thrust_right"/>
  </sensor>
</mujoco>
