<!-- Scene "panda", contact mode "contact". Composed from the parts; holds no constants itself. -->
<mujoco model="phypush_panda_contact">
  <include file="common.xml"/>
  <include file="table.xml"/>
  <include file="panda.xml"/>
  <include file="cube_contact.xml"/>
</mujoco>
