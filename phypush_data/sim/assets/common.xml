<!-- Simulation options shared by every PhyPush scene.
     2 ms steps: facts §3/§5 found 1 ms and 2 ms within 5 % of each other on every figure, and 2 ms
     halves the cost. implicitfast integrates the actuators' velocity feedback (kv) implicitly, so
     the stiff joint impedance and the slider's velocity servo stay stable at 2 ms. Elliptic cones:
     pyramidal cones under-estimate friction off-axis (0.707 μ at 45°). -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"/>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <default>
    <!-- Collision bits: 1 = table, 2 = pusher/cube. The planar cube has bit 2 only, so it never
         touches the table (its friction is a joint frictionloss); the free cube has both. -->
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>
</mujoco>
