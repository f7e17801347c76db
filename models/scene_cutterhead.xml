<!--
  Tunnel-boring-machine cutting wheel mock-up in front of the arm (Rubrecht et al. 2012, Sect. 5.3, Fig. 8).

  The arm stands at the origin facing +x. The cutting wheel is a disc of radius 2.6 m whose face is at
  x = 2.1 m, centred 1.3 m above the floor. On the face: four radial spokes (capsules), one horizontal
  box beam, six disc cutters (cylinders, rolling axis along y or z) each in a tool holder (box), and a
  centre cone (sphere). A side wall of the tunnel stands at y = -1.7 m, and the floor is a plane at z = 0.
  All environment geoms are convex primitives: plane, sphere, capsule, box, cylinder.
-->
<mujoco model="arm6_cutterhead">
  <include file="arm6.xml"/>
  <worldbody>
    <geom name="floor" class="env" type="plane" size="0 0 1" rgba="0.4 0.4 0.4 1"/>
    <body name="cutterhead" pos="2.1 0 1.3" childclass="env">
      <!-- The wheel: axis along x, front face at local x = 0 (world x = 2.1). -->
      <geom name="wheel" type="cylinder" size="2.6 0.2" pos="0.2 0 0" euler="0 1.5708 0"/>
      <geom name="centre_cone" type="sphere" size="0.3" pos="0 0 0"/>
      <!-- Spokes lying on the face. -->
      <geom name="spoke_up" type="capsule" size="0.1" fromto="-0.1 0 0.35  -0.1 0 2.4"/>
      <geom name="spoke_down" type="capsule" size="0.1" fromto="-0.1 0 -0.35  -0.1 0 -1.2"/>
      <geom name="spoke_left" type="capsule" size="0.1" fromto="-0.1 0.35 0  -0.1 2.4 0"/>
      <geom name="spoke_right" type="capsule" size="0.1" fromto="-0.1 -0.35 0  -0.1 -2.4 0"/>
      <geom name="beam_diag" type="box" size="0.08 0.9 0.07" pos="-0.08 0.9 0.9" euler="0.785398 0 0"/>
      <!-- Disc cutters (cylinders) and their tool holders (boxes). -->
      <geom name="holder_1" type="box" size="0.12 0.16 0.26" pos="-0.12 0.8 -0.7"/>
      <geom name="cutter_1" type="cylinder" size="0.2 0.035" pos="-0.3 0.8 -0.7" euler="1.5708 0 0"/>
      <geom name="holder_2" type="box" size="0.12 0.16 0.26" pos="-0.12 -0.9 0.6"/>
      <geom name="cutter_2" type="cylinder" size="0.2 0.035" pos="-0.3 -0.9 0.6" euler="1.5708 0 0"/>
      <geom name="holder_3" type="box" size="0.12 0.26 0.16" pos="-0.12 -0.7 -0.75"/>
      <geom name="cutter_3" type="cylinder" size="0.2 0.035" pos="-0.3 -0.7 -0.75"/>
      <geom name="holder_4" type="box" size="0.12 0.16 0.26" pos="-0.12 1.5 0.5"/>
      <geom name="cutter_4" type="cylinder" size="0.2 0.035" pos="-0.3 1.5 0.5" euler="1.5708 0 0"/>
      <geom name="holder_5" type="box" size="0.12 0.26 0.16" pos="-0.12 0.3 1.3"/>
      <geom name="cutter_5" type="cylinder" size="0.2 0.035" pos="-0.3 0.3 1.3"/>
      <geom name="holder_6" type="box" size="0.12 0.16 0.26" pos="-0.12 -1.6 -0.1"/>
      <geom name="cutter_6" type="cylinder" size="0.2 0.035" pos="-0.3 -1.6 -0.1" euler="1.5708 0 0"/>
    </body>
    <!-- Tunnel side wall. -->
    <geom name="side_wall" class="env" type="box" size="1.5 0.1 1.5" pos="0.8 -1.8 1.5"/>
    <!-- A maintenance platform rail behind-left of the arm. -->
    <geom name="rail" class="env" type="capsule" size="0.05" fromto="-0.8 1.2 1.0  0.8 1.2 1.0"/>
  </worldbody>
</mujoco>
