<!-- Scene "slider", contact mode "planar". Composed from the parts; holds no constants itself. -->
<mujoco model="phypush_slider_planar">
  <include file="common.xml"/>
  <include file="table.xml"/>
  <include file="slider.xml"/>
  <include file="cube_planar.xml"/>
</mujoco>
