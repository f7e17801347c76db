<!--
  The 7-DOF mesh arm (arm7_mesh.xml) in a cluttered cell: a floor, a table, a shelf,
  a column, a ball, an ellipsoidal lamp, a mesh rock and a rail (tools/make_mesh_arm.py).
-->
<mujoco model="arm7_mesh_clutter">
  <include file="arm7_mesh.xml"/>
  <asset>
    <mesh name="rock" vertex="0.01699 -0.01389 0.05771 0.01442 -0.05727 0.03314 0.06674 0.03770 -0.02401 -0.08070 -0.03092 0.00176 -0.07906 -0.00579 -0.02824 -0.06825 -0.03945 -0.01965 0.03284 0.06468 -0.00684 0.07884 -0.02985 0.01352 0.06927 0.00561 -0.03800 -0.07882 -0.03045 0.01255 -0.08710 -0.01403 -0.00916 0.07139 0.02204 0.03127 -0.05718 -0.00882 0.04571 0.05439 -0.03566 0.03676"/>
  </asset>
  <worldbody>
    <geom name="floor" class="env" type="plane" size="0 0 1"/>
    <geom name="table" class="env" type="box" size="0.3 0.4 0.02" pos="0.75 0 0.4"/>
    <geom name="shelf" class="env" type="box" size="0.25 0.15 0.015" pos="-0.1 0.7 0.9"/>
    <geom name="column" class="env" type="cylinder" size="0.08 0.7" pos="-0.6 -0.5 0.7"/>
    <geom name="ball" class="env" type="sphere" size="0.1" pos="0.0 -0.75 1.1"/>
    <geom name="lamp" class="env" type="ellipsoid" size="0.12 0.08 0.05" pos="0.4 0.3 1.55"/>
    <geom name="rock" class="env" type="mesh" mesh="rock" pos="0.7 -0.2 0.5"/>
    <geom name="rail" class="env" type="capsule" size="0.03" fromto="-0.6 0.4 1.5 -0.1 0.6 1.6"/>
  </worldbody>
</mujoco>
