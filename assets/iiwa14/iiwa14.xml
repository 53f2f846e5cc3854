<!--
  KUKA LBR iiwa 14 R820 with a two-finger parallel gripper, built from primitive geoms.

  Kinematics (published data sheet): base to joint 2 0.36 m, joint 2 to joint 4 0.42 m,
  joint 4 to joint 6 0.40 m, joint 6 to flange 0.126 m; joint axes z, y, z, -y, z, y, z;
  limits +-170, +-120, +-170, +-120, +-170, +-120, +-175 degrees. About 30 kg in all.

  Included at the top level of a scene; it adds defaults, the arm in the world body, the
  actuators and the sensors. The arm links do not collide (only the gripper touches the
  world), which keeps the MJX contact set small; joint limits keep the links apart.
-->
<mujocoinclude>
  <default>
    <default class="iiwa">
      <joint damping="2" armature="0.2" limited="true"/>
      <geom type="capsule" contype="0" conaffinity="0" rgba="0.95 0.5 0.1 1" group="1"/>
      <position kp="4000" kv="120" ctrllimited="true" forcelimited="true" forcerange="-320 320"/>
      <default class="iiwa_wrist">
        <joint damping="0.5" armature="0.05"/>
        <position kp="1000" kv="25" forcerange="-110 110"/>
      </default>
    </default>
    <default class="gripper">
      <geom type="box" contype="0" conaffinity="0" rgba="0.25 0.25 0.28 1" group="1"/>
      <default class="finger_pad">
        <!-- Pads are the only robot geoms with collision (group bit 2): they touch the objects, not the
             table; the workspace floor keeps the fingertips above it (envs/iiwa.py). -->
        <geom contype="2" conaffinity="1" friction="1.5 0.01 0.001" condim="3" rgba="0.1 0.1 0.1 1"
              solref="0.01 1" solimp="0.95 0.99 0.001"/>
      </default>
      <!-- Damping caps the closing speed near 0.4 m/s (25 N / 60): 4 mm per 10 ms physics step,
           against solid objects (the cube, the green cup's collision hull). -->
      <joint type="slide" damping="60" armature="0.01" limited="true" range="0 0.06"/>
      <!-- Fingers: 20 N of squeeze on a 5 cm object (at most 25 N). The reference's fingers are
           weak (force limit 2.5), but our soft pad contacts creep under a steady torque: with
           half this grip the reference's 0.5 kg cup, held 4 cm off its centre, turns and slides
           out of the pads within two seconds. -->
      <position kp="800" kv="40" ctrllimited="true" ctrlrange="0 0.06" forcelimited="true"
                forcerange="-25 25"/>
    </default>
  </default>

  <worldbody>
    <body name="iiwa_base" childclass="iiwa">
      <geom type="cylinder" size="0.11 0.08" pos="0 0 0.08" mass="4" rgba="0.3 0.3 0.3 1"/>
      <body name="link1" gravcomp="1" pos="0 0 0.1575">
        <joint name="joint1" axis="0 0 1" range="-2.967 2.967"/>
        <geom fromto="0 0 0 0 0 0.2025" size="0.07" mass="4"/>
        <body name="link2" gravcomp="1" pos="0 0 0.2025">
          <joint name="joint2" axis="0 1 0" range="-2.094 2.094"/>
          <geom fromto="0 0 0 0 0 0.21" size="0.07" mass="4"/>
          <body name="link3" gravcomp="1" pos="0 0 0.21">
            <joint name="joint3" axis="0 0 1" range="-2.967 2.967"/>
            <geom fromto="0 0 0 0 0 0.21" size="0.065" mass="3.5"/>
            <body name="link4" gravcomp="1" pos="0 0 0.21">
              <joint name="joint4" axis="0 -1 0" range="-2.094 2.094"/>
              <geom fromto="0 0 0 0 0 0.2" size="0.065" mass="3.5"/>
              <body name="link5" gravcomp="1" pos="0 0 0.2">
                <joint name="joint5" axis="0 0 1" range="-2.967 2.967" class="iiwa_wrist"/>
                <geom fromto="0 0 0 0 0 0.2" size="0.06" mass="3"/>
                <body name="link6" gravcomp="1" pos="0 0 0.2">
                  <joint name="joint6" axis="0 1 0" range="-2.094 2.094" class="iiwa_wrist"/>
                  <geom fromto="0 0 0 0 0 0.081" size="0.06" mass="2.5"/>
                  <body name="link7" gravcomp="1" pos="0 0 0.081">
                    <joint name="joint7" axis="0 0 1" range="-3.054 3.054" class="iiwa_wrist"/>
                    <geom type="cylinder" size="0.045 0.0225" pos="0 0 0.0225" mass="0.8"
                          rgba="0.3 0.3 0.3 1"/>
                    <!-- Flange at 0.126 m beyond joint 6; the hand hangs below it. -->
                    <body name="hand" gravcomp="1" pos="0 0 0.045" childclass="gripper">
                      <geom size="0.025 0.07 0.015" pos="0 0 0.015" mass="0.6"/>
                      <site name="grasp" pos="0 0 0.1" size="0.005" rgba="1 0 0 0.5" group="4"/>
                      <body name="finger_left" gravcomp="1">
                        <joint name="finger_left" axis="0 1 0"/>
                        <geom size="0.012 0.006 0.045" pos="0 0.006 0.075" mass="0.05"/>
                        <geom name="pad_left" class="finger_pad" size="0.012 0.004 0.02"
                              pos="0 0.004 0.1" mass="0.02"/>
                        <site name="pad_left" size="0.013 0.006 0.021" pos="0 0.004 0.1" type="box"
                              group="4"/>
                      </body>
                      <body name="finger_right" gravcomp="1">
                        <joint name="finger_right" axis="0 -1 0"/>
                        <geom size="0.012 0.006 0.045" pos="0 -0.006 0.075" mass="0.05"/>
                        <geom name="pad_right" class="finger_pad" size="0.012 0.004 0.02"
                              pos="0 -0.004 0.1" mass="0.02"/>
                        <site name="pad_right" size="0.013 0.006 0.021" pos="0 -0.004 0.1"
                              type="box" group="4"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="joint1" joint="joint1" class="iiwa" ctrlrange="-2.967 2.967"/>
    <position name="joint2" joint="joint2" class="iiwa" ctrlrange="-2.094 2.094"/>
    <position name="joint3" joint="joint3" class="iiwa" ctrlrange="-2.967 2.967"/>
    <position name="joint4" joint="joint4" class="iiwa" ctrlrange="-2.094 2.094"/>
    <position name="joint5" joint="joint5" class="iiwa_wrist" ctrlrange="-2.967 2.967"/>
    <position name="joint6" joint="joint6" class="iiwa_wrist" ctrlrange="-2.094 2.094"/>
    <position name="joint7" joint="joint7" class="iiwa_wrist" ctrlrange="-3.054 3.054"/>
    <position name="gripper" joint="finger_left" class="gripper"/>
  </actuator>

  <!-- The two fingers are coupled like a parallel-jaw linkage, so they close symmetrically. -->
  <equality>
    <joint joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>

  <sensor>
    <touch name="pad_left" site="pad_left"/>
    <touch name="pad_right" site="pad_right"/>
  </sensor>
</mujocoinclude>
