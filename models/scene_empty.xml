<!-- The arm alone (no environment except its own pedestal). -->
<mujoco model="arm6_empty">
  <include file="arm6.xml"/>
</mujoco>
