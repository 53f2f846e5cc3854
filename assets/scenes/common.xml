<!--
  Shared pieces of every task scene: simulator options, the table, lights and the two cameras.
  Robot base at the origin, table top at z = 0.

  Options are chosen for MJX speed while a grasp still holds and a stack still stands:
  implicitfast integration, Newton with few iterations (the cup scenes raise them to 30),
  pyramidal friction cones.
-->
<mujocoinclude>
  <option timestep="0.01" integrator="implicitfast" solver="Newton" iterations="6"
          ls_iterations="6" cone="pyramidal" impratio="1">
    <flag eulerdamp="disable"/>
  </option>
  <visual>
    <headlight diffuse="0.3 0.3 0.3" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <global offwidth="640" offheight="480"/>
  </visual>
  <default>
    <default class="object">
      <!-- Objects touch each other, the table and the finger pads (contype 1, conaffinity 1|2). -->
      <geom type="box" contype="1" conaffinity="3" condim="3" friction="0.8 0.01 0.001"
            solref="0.01 1" solimp="0.95 0.99 0.001"/>
    </default>
    <!-- Cup scenes list their contacts as explicit pairs (assets/scenes/cups.md): their geoms
         collide with nothing by default, and each pair carries the friction and softness that a
         dynamic contact of its two geoms would have. -->
    <default class="cup_visual">
      <geom type="box" contype="0" conaffinity="0" mass="0" group="1"/>
    </default>
    <default class="cup_collision">
      <geom type="box" contype="0" conaffinity="0" mass="0" group="3" rgba="0 0 0 0"/>
    </default>
    <default class="object_pair">
      <pair condim="3" friction="0.8 0.8 0.01 0.001 0.001" solref="0.01 1"
            solimp="0.95 0.99 0.001"/>
    </default>
    <default class="pad_pair">
      <pair condim="3" friction="1.5 1.5 0.01 0.001 0.001" solref="0.01 1"
            solimp="0.95 0.99 0.001"/>
    </default>
  </default>
  <worldbody>
    <light name="top" pos="0.55 0 1.5" dir="0 0 -1" directional="true" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <!-- The collision surface of the table is a plane; the box below it is only for looks. -->
    <geom name="table" type="plane" size="0.6 0.6 0.01" pos="0.55 0 0" contype="0" conaffinity="1"
          friction="0.8 0.01 0.001" rgba="0.75 0.7 0.62 1"/>
    <geom name="table_body" type="box" size="0.6 0.6 0.02" pos="0.55 0 -0.021" contype="0"
          conaffinity="0" rgba="0.55 0.45 0.35 1"/>
    <!-- Both cameras look at (0.55, 0, 0) from 0.8 m, 60 degrees down, from either side. -->
    <camera name="left" pos="0.55 -0.4 0.6928" xyaxes="1 0 0 0 0.866 0.5" fovy="45"/>
    <camera name="right" pos="0.55 0.4 0.6928" xyaxes="-1 0 0 0 -0.866 0.5" fovy="45"/>
  </worldbody>
</mujocoinclude>
