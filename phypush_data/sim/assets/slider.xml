<!-- Light test scene: the pusher is one 5 kg carriage on a slide joint along +y, driven by a
     velocity servo (force = kv (v_cmd - v)). No integral action: under a steady friction load the
     carriage runs μ m g / kv slow (at most 20.6 N / 1000 = 21 mm/s), and kv v_cmd = 80 N exceeds
     the largest friction μ_max m_max g = 20.6 N, so no box stalls it (facts §3). The time constant
     mass/kv = 5 ms is longer than two 2 ms steps; implicitfast keeps the servo stable.
     The pad is the Panda pusher's: same size, friction, solref, priority, and start (30 mm gap). -->
<mujoco>
  <worldbody>
    <body name="carriage" pos="0.47 -0.110 0.035">
      <inertial mass="5" pos="0 0 0" diaginertia="0.01 0.01 0.01"/>
      <joint name="pusher_y" type="slide" axis="0 1 0" damping="0" armature="0"/>
      <geom name="pusher" type="box" size="0.06 0.005 0.02" friction="0.15 0 0" condim="3"
            priority="2" solref="0.005 1" contype="2" conaffinity="2" density="0"
            rgba="0.9 0.4 0.1 1"/>
      <site name="ee" pos="0 0 0" size="0.004"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="pusher_servo" joint="pusher_y" kv="1000"/>
  </actuator>
  <sensor>
    <contact name="pusher_on_cube" geom1="pusher" geom2="cube" num="1" data="found force"
             reduce="netforce"/>
  </sensor>
</mujoco>
