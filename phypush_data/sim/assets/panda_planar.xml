<!-- Scene "panda", contact mode "planar". Composed from the parts; holds no constants itself. -->
<mujoco model="phypush_panda_planar">
  <include file="common.xml"/>
  <include file="table.xml"/>
  <include file="panda.xml"/>
  <include file="cube_planar.xml"/>
</mujoco>
