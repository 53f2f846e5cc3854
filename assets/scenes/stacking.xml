<!-- Stacking: put the green 5 cm cube on the purple one. -->
<mujoco model="stacking">
  <compiler angle="radian" autolimits="true"/>
  <include file="common.xml"/>
  <include file="../iiwa14/iiwa14.xml"/>
  <worldbody>
    <body name="object0" pos="0.5 0.1 0.025">
      <freejoint name="object0"/>
      <geom name="green_cube" class="object" size="0.025 0.025 0.025" mass="0.1" rgba="0.1 0.8 0.2 1"/>
    </body>
    <body name="object1" pos="0.6 -0.1 0.025">
      <freejoint name="object1"/>
      <geom name="purple_cube" class="object" size="0.025 0.025 0.025" mass="0.1" rgba="0.55 0.2 0.8 1"/>
    </body>
  </worldbody>
</mujoco>
