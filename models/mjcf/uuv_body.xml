<mujoco>
  <!-- Contents of the hull body (geoms, sites, camera, both fins), included inside
       <body name="hull"> by uuv.xml, uuv_free.xml and tank_rig.xml. Frames: hull x
       forward, y to port, z up (docs/conventions.md). Sizes in README.md. -->
  <!-- Hull: prolate spheroid, length 0.6 m, diameter 0.15 m. -->
  <geom name="hull_collision" class="collision" type="ellipsoid" size="0.3 0.075 0.075"/>
  <geom name="hull_visual" class="visual" type="ellipsoid" size="0.3 0.075 0.075" material="hull"/>
  <geom name="hull_nose" class="visual" type="sphere" size="0.012" pos="0.295 0 0" material="accent"/>
  <geom name="hull_keel" class="visual" type="box" size="0.08 0.003 0.015" pos="-0.05 0 -0.075"
    material="accent"/>
  <site name="hull_center" pos="0 0 0"/>
  <!-- Thrust acts at the fin roots, along hull x (the pair's thrust split in half). -->
  <site name="thrust_left" pos="0 0.075 0"/>
  <site name="thrust_right" pos="0 -0.075 0"/>
  <!-- Side view that follows the hull (trackcom keeps a world-fixed orientation). -->
  <camera name="side" mode="trackcom" pos="0 -1.4 0.2" xyaxes="1 0 0 0 0.14 1"/>

  <!-- Left fin: stroke hinge about hull x at the root (tip-up positive), then pitch
       hinge about the span axis through mid-chord (leading edge down positive). -->
  <body name="fin_left" pos="0 0.075 0" gravcomp="1">
    <joint name="stroke_left" class="fin" axis="1 0 0"/>
    <!-- Servo horn at the root: the stroke body's own (small) mass. -->
    <geom name="fin_left_root_collision" class="collision" type="cylinder" size="0.008 0.006"
      zaxis="0 1 0" pos="0 -0.006 0"/>
    <geom name="fin_left_root_visual" class="visual" type="cylinder" size="0.008 0.006"
      zaxis="0 1 0" pos="0 -0.006 0" material="accent"/>
    <body name="fin_left_blade" gravcomp="1">
      <joint name="pitch_left" class="fin" axis="0 1 0"/>
      <!-- Plate span 0.14 m (along +y), chord 0.07 m (along x), thickness 4 mm; centred
           on the pitch axis so its centre of mass lies on both hinge axes' plane. -->
      <geom name="fin_left_collision" class="collision" type="box" size="0.035 0.07 0.002"
        pos="0 0.07 0"/>
      <geom name="fin_left_visual" class="visual" type="box" size="0.035 0.07 0.002"
        pos="0 0.07 0" material="fin"/>
      <geom name="fin_left_leading_edge" class="visual" type="capsule" size="0.0025"
        fromto="0.035 0.002 0 0.035 0.138 0" material="accent"/>
      <site name="fin_left_tip" pos="0 0.14 0"/>
    </body>
  </body>

  <!-- Right fin: the mirror image in y (stroke axis -x so tip-up is positive). -->
  <body name="fin_right" pos="0 -0.075 0" gravcomp="1">
    <joint name="stroke_right" class="fin" axis="-1 0 0"/>
    <!-- Servo horn at the root: the stroke body's own (small) mass. -->
    <geom name="fin_right_root_collision" class="collision" type="cylinder" size="0.008 0.006"
      zaxis="0 1 0" pos="0 0.006 0"/>
    <geom name="fin_right_root_visual" class="visual" type="cylinder" size="0.008 0.006"
      zaxis="0 1 0" pos="0 0.006 0" material="accent"/>
    <body name="fin_right_blade" gravcomp="1">
      <joint name="pitch_right" class="fin" axis="0 1 0"/>
      <geom name="fin_right_collision" class="collision" type="box" size="0.035 0.07 0.002"
        pos="0 -0.07 0"/>
      <geom name="fin_right_visual" class="visual" type="box" size="0.035 0.07 0.002"
        pos="0 -0.07 0" material="fin"/>
      <geom name="fin_right_leading_edge" class="visual" type="capsule" size="0.0025"
        fromto="0.035 -0.002 0 0.035 -0.138 0" material="accent"/>
      <site name="fin_right_tip" pos="0 -0.14 0"/>
    </body>
  </body>
</mujoco>
