<!-- The table top: the plane z = 0. Its friction never matters: the cube geom has the higher
     priority, so box-table contacts use the cube's friction (exactly the sampled μ). -->
<mujoco>
  <worldbody>
    <light name="sun" pos="0.4 -0.4 2" dir="0 0.2 -1" directional="true"/>
    <geom name="table" type="plane" size="1.5 1.5 0.05" rgba="0.55 0.45 0.35 1"
          contype="1" conaffinity="1" priority="0" friction="1 0 0"/>
  </worldbody>
</mujoco>
