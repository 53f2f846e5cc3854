<!-- Block-cup: put the green 5 cm cube into the blue cup (15 cm tall, 6 cm square opening). -->
<mujoco model="block_cup">
  <compiler angle="radian" autolimits="true"/>
  <include file="common.xml"/>
  <include file="cup_solver.xml"/>
  <include file="../iiwa14/iiwa14.xml"/>
  <worldbody>
    <body name="object0" pos="0.5 0.1 0.025">
      <freejoint name="object0"/>
      <geom name="green_cube" class="object" contype="0" conaffinity="0" size="0.025 0.025 0.025" mass="0.1" rgba="0.1 0.8 0.2 1"/>
    </body>
    <!-- Blue cup (SPEC §1): 15 cm tall, 6 cm square outside, 1 mm walls and bottom (5.8 cm inside),
         0.5 kg with its centre of mass at its centre; body origin at that centre. Seen: the 1 mm
         walls. Collided: the 1 mm bottom on the table; walls 3 mm thick whose inner faces are the
         cup's inner faces (outer faces 2 mm out), and a 15 mm floor under the 1 mm bottom's top
         face, so that nothing dropped in passes through (assets/scenes/cups.md). -->
    <body name="object1" pos="0.6 -0.1 0.075">
      <freejoint name="object1"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="8e-4 8e-4 8e-4"/>
      <geom name="blue_cup_base" class="cup_visual" size="0.03 0.03 0.0005" pos="0 0 -0.0745" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_wall_px" class="cup_visual" size="0.0005 0.03 0.075" pos="0.0295 0 0" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_wall_nx" class="cup_visual" size="0.0005 0.03 0.075" pos="-0.0295 0 0" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_wall_py" class="cup_visual" size="0.029 0.0005 0.075" pos="0 0.0295 0" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_wall_ny" class="cup_visual" size="0.029 0.0005 0.075" pos="0 -0.0295 0" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_floor" class="cup_collision" size="0.029 0.029 0.0075" pos="0 0 -0.0815"/>
      <geom name="blue_cup_px" class="cup_collision" size="0.0015 0.032 0.075" pos="0.0305 0 0"/>
      <geom name="blue_cup_nx" class="cup_collision" size="0.0015 0.032 0.075" pos="-0.0305 0 0"/>
      <geom name="blue_cup_py" class="cup_collision" size="0.029 0.0015 0.075" pos="0 0.0305 0"/>
      <geom name="blue_cup_ny" class="cup_collision" size="0.029 0.0015 0.075" pos="0 -0.0305 0"/>
    </body>
  </worldbody>
  <!-- Every contact that can happen (assets/scenes/cups.md): 6 plane-box and 15 box-box pairs. -->
  <contact>
    <pair class="object_pair" geom1="table" geom2="green_cube"/>
    <pair class="object_pair" geom1="table" geom2="blue_cup_base"/>
    <pair class="object_pair" geom1="table" geom2="blue_cup_px"/>
    <pair class="object_pair" geom1="table" geom2="blue_cup_nx"/>
    <pair class="object_pair" geom1="table" geom2="blue_cup_py"/>
    <pair class="object_pair" geom1="table" geom2="blue_cup_ny"/>
    <pair class="pad_pair" geom1="pad_left" geom2="green_cube"/>
    <pair class="pad_pair" geom1="pad_right" geom2="green_cube"/>
    <pair class="object_pair" geom1="blue_cup_floor" geom2="green_cube"/>
    <pair class="object_pair" geom1="blue_cup_px" geom2="green_cube"/>
    <pair class="object_pair" geom1="blue_cup_nx" geom2="green_cube"/>
    <pair class="object_pair" geom1="blue_cup_py" geom2="green_cube"/>
    <pair class="object_pair" geom1="blue_cup_ny" geom2="green_cube"/>
    <pair class="pad_pair" geom1="blue_cup_px" geom2="pad_left"/>
    <pair class="pad_pair" geom1="blue_cup_nx" geom2="pad_left"/>
    <pair class="pad_pair" geom1="blue_cup_py" geom2="pad_left"/>
    <pair class="pad_pair" geom1="blue_cup_ny" geom2="pad_left"/>
    <pair class="pad_pair" geom1="blue_cup_px" geom2="pad_right"/>
    <pair class="pad_pair" geom1="blue_cup_nx" geom2="pad_right"/>
    <pair class="pad_pair" geom1="blue_cup_py" geom2="pad_right"/>
    <pair class="pad_pair" geom1="blue_cup_ny" geom2="pad_right"/>
  </contact>
</mujoco>
