<!-- Scene "slider", contact mode "contact". Composed from the parts; holds no constants itself. -->
<mujoco model="phypush_slider_contact">
  <include file="common.xml"/>
  <include file="table.xml"/>
  <include file="slider.xml"/>
  <include file="cube_contact.xml"/>
</mujoco>
