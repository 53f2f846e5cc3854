<!-- Cup-cup: put the green cup (5 cm opening) into the blue cup (6 cm opening); both 15 cm tall. -->
<mujoco model="cup_cup">
  <compiler angle="radian" autolimits="true"/>
  <include file="common.xml"/>
  <include file="../iiwa14/iiwa14.xml"/>
  <worldbody>
    <!-- Green cup: 2 mm walls round a 5 cm opening (5.4 cm outside, 3 mm clear of the blue cup per side), 15 mm bottom (thick enough that a dropped cube cannot pass into it in one 10 ms step). -->
    <body name="object0" pos="0.5 0.1 0.075">
      <freejoint name="object0"/>
      <geom name="green_cup_bottom" class="object" size="0.025 0.025 0.0075" pos="0 0 -0.0675" mass="0.04" rgba="0.1 0.8 0.2 1"/>
      <geom name="green_cup_px" class="object" size="0.001 0.027 0.075" pos="0.026 0 0" mass="0.015" rgba="0.1 0.8 0.2 1"/>
      <geom name="green_cup_nx" class="object" size="0.001 0.027 0.075" pos="-0.026 0 0" mass="0.015" rgba="0.1 0.8 0.2 1"/>
      <geom name="green_cup_py" class="object" size="0.025 0.001 0.075" pos="0 0.026 0" mass="0.015" rgba="0.1 0.8 0.2 1"/>
      <geom name="green_cup_ny" class="object" size="0.025 0.001 0.075" pos="0 -0.026 0" mass="0.015" rgba="0.1 0.8 0.2 1"/>
    </body>
    <!-- Blue cup: 4 mm walls round a 6 cm opening, 15 mm bottom (thick enough that a dropped cube cannot pass into it in one 10 ms step). -->
    <body name="object1" pos="0.6 -0.1 0.075">
      <freejoint name="object1"/>
      <geom name="blue_cup_bottom" class="object" size="0.03 0.03 0.0075" pos="0 0 -0.0675" mass="0.06" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_px" class="object" size="0.002 0.034 0.075" pos="0.032 0 0" mass="0.02" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_nx" class="object" size="0.002 0.034 0.075" pos="-0.032 0 0" mass="0.02" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_py" class="object" size="0.03 0.002 0.075" pos="0 0.032 0" mass="0.02" rgba="0.15 0.3 0.9 1"/>
      <geom name="blue_cup_ny" class="object" size="0.03 0.002 0.075" pos="0 -0.032 0" mass="0.02" rgba="0.15 0.3 0.9 1"/>
    </body>
  </worldbody>
</mujoco>
