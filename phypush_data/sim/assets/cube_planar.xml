<!-- 15 cm cube moving in the table plane only: slide x, slide y, hinge z (all through the centre).
     Table friction is exact Coulomb: each slide joint gets frictionloss = μ·m·g and the hinge
     μ·m·g·r̄ (r̄ = mean distance of the base square from its centre), set per push by scene.py.
     The cube has no table contact (collision bit 2 only); the normal load is m·g by construction. -->
<mujoco>
  <worldbody>
    <body name="cube" pos="0.47 0 0.075">
      <joint name="cube_x" type="slide" axis="1 0 0" frictionloss="1"/>
      <joint name="cube_y" type="slide" axis="0 1 0" frictionloss="1"/>
      <joint name="cube_yaw" type="hinge" axis="0 0 1" frictionloss="0.01"/>
      <geom name="cube" type="box" size="0.075 0.075 0.075" mass="1" friction="0.4 0 0"
            condim="3" priority="1" contype="2" conaffinity="2" rgba="0.2 0.5 0.9 1"/>
    </body>
  </worldbody>
</mujoco>
