<!-- A differential-drive robot: a round chassis on two driven wheels (velocity actuators on hinge
     joints) and two passive frictionless casters (2 mm above the floor, so the wheels carry the
     weight and keep their grip), with a mast that carries the egocentric camera.
     It moves only through wheel-floor friction, so walls stop it. Body frame: +x forward, +z up. -->
<mujoco>
  <default>
    <default class="robot">
      <geom contype="1" conaffinity="1" friction="1.5 0.005 0.0001"/>
      <default class="caster">
        <geom type="sphere" size="0.04" condim="1" priority="1" friction="0 0 0"/>
      </default>
      <default class="robot_visual">
        <geom contype="0" conaffinity="0" mass="0"/>
      </default>
    </default>
  </default>
  <asset>
    <material name="robot_body" rgba="0.20 0.35 0.65 1" specular="0.3"/>
    <material name="robot_dark" rgba="0.12 0.12 0.12 1" specular="0.1"/>
  </asset>
  <!-- Wheels touch the floor through a sphere (a single contact point, hidden in group 4) so that
       turning in place does not scrub the tyre edges; the visible tyre is a cylinder. -->
  <worldbody>
    <body name="robot" pos="0 0 0" childclass="robot">
      <freejoint name="robot_root"/>
      <geom name="chassis" type="cylinder" size="0.25 0.06" pos="0 0 0.13" mass="9" material="robot_body"/>
      <geom name="caster_front" class="caster" pos="0.18 0 0.042" mass="0.1"/>
      <geom name="caster_back" class="caster" pos="-0.18 0 0.042" mass="0.1"/>
      <geom name="mast" class="robot_visual" type="cylinder" size="0.02 0.66" pos="0 0 0.85" material="robot_dark"/>
      <geom name="head" class="robot_visual" type="box" size="0.05 0.07 0.04" pos="0.02 0 1.5" material="robot_dark"/>
      <geom name="nose" class="robot_visual" type="box" size="0.04 0.03 0.02" pos="0.22 0 0.2" material="robot_dark"/>
      <!-- Looks along body +x, pitched 10 degrees down; 45 degrees vertical field of view. -->
      <camera name="ego" pos="0.08 0 1.5" xyaxes="0 -1 0 0.1736 0 0.9848" fovy="45"/>
      <body name="wheel_left" pos="0 0.2 0.1">
        <joint name="wheel_left" type="hinge" axis="0 1 0" damping="0.01" armature="0.02"/>
        <geom name="wheel_left" type="sphere" size="0.1" mass="0.5" group="4"/>
        <geom name="tyre_left" class="robot_visual" type="cylinder" size="0.1 0.025" euler="90 0 0" material="robot_dark"/>
      </body>
      <body name="wheel_right" pos="0 -0.2 0.1">
        <joint name="wheel_right" type="hinge" axis="0 1 0" damping="0.01" armature="0.02"/>
        <geom name="wheel_right" type="sphere" size="0.1" mass="0.5" group="4"/>
        <geom name="tyre_right" class="robot_visual" type="cylinder" size="0.1 0.025" euler="90 0 0" material="robot_dark"/>
      </body>
    </body>
  </worldbody>
  <!-- The motor controller mixes two servos, as a differential-drive base controller does: one on
       the wheels' mean speed (driving) and one on their half difference (steering). A forward
       command after a turn then stops the rotation at once instead of keeping the wheels' speed
       difference while both accelerate at their torque limit. Force limits keep the combined wheel
       force under the tyres' grip (friction 1.5), so the wheels do not spin. -->
  <tendon>
    <fixed name="drive">
      <joint joint="wheel_left" coef="0.5"/>
      <joint joint="wheel_right" coef="0.5"/>
    </fixed>
    <fixed name="steer">
      <joint joint="wheel_left" coef="-0.5"/>
      <joint joint="wheel_right" coef="0.5"/>
    </fixed>
  </tendon>
  <actuator>
    <velocity name="drive" tendon="drive" kv="4" forcerange="-5 5"/>
    <velocity name="steer" tendon="steer" kv="10" forcerange="-8 8"/>
  </actuator>
</mujoco>
