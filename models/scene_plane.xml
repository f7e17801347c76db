<!--
  Experiment 3 of Rubrecht et al. 2012 (Sect. 5.4, Fig. 12): the arm above an infinite horizontal plane.
  The plane is at z = 0.45 m, just below the top of the pedestal (0.5 m), so the arm works above it.
-->
<mujoco model="arm6_plane">
  <include file="arm6.xml"/>
  <worldbody>
    <geom name="table_plane" class="env" type="plane" size="0 0 1" pos="0 0 0.45" rgba="0.3 0.5 0.7 1"/>
  </worldbody>
  <contact>
    <!-- The turret and upper arm pass through the plane at the pedestal; keep only the links above. -->
    <exclude body1="world" body2="link1"/>
  </contact>
</mujoco>
