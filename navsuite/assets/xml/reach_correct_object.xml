<!-- Reach the correct object: two white pedestals (1.4-1.7 m, set by sinking a 1.7 m column into the
     floor) carrying golden objects of one material: the trophy and one of four distractors. Unused
     distractors wait under the floor. -->
<mujoco model="reach_correct_object">
  <include file="common.xml"/>
  <include file="robot.xml"/>
  <worldbody>
    <body name="pedestal_0" mocap="true" pos="2 1 0">
      <geom name="pedestal_0" type="cylinder" size="0.2 0.85" pos="0 0 0.85" material="white" class="static"/>
    </body>
    <body name="pedestal_1" mocap="true" pos="2 -1 0">
      <geom name="pedestal_1" type="cylinder" size="0.2 0.85" pos="0 0 0.85" material="white" class="static"/>
    </body>
    <!-- Each object's frame sits at its base. -->
    <body name="trophy" mocap="true" pos="2 1 1.7">
      <geom type="box" size="0.08 0.06 0.025" pos="0 0 0.025" material="gold" class="visual"/>
      <geom type="cylinder" size="0.022 0.06" pos="0 0 0.11" material="gold" class="visual"/>
      <geom type="cylinder" size="0.09 0.09" pos="0 0 0.26" material="gold" class="visual"/>
      <geom type="capsule" size="0.018" fromto="0.09 0 0.32 0.15 0 0.22" material="gold" class="visual"/>
      <geom type="capsule" size="0.018" fromto="-0.09 0 0.32 -0.15 0 0.22" material="gold" class="visual"/>
    </body>
    <body name="ball" mocap="true" pos="0 0 1.7">
      <geom type="sphere" size="0.2" pos="0 0 0.2" material="gold" class="visual"/>
    </body>
    <body name="bottle" mocap="true" pos="0 0 1.7">
      <geom type="cylinder" size="0.035 0.14" pos="0 0 0.14" material="gold" class="visual"/>
      <geom type="capsule" size="0.015 0.045" pos="0 0 0.32" material="gold" class="visual"/>
    </body>
    <body name="lamp" mocap="true" pos="0 0 1.7">
      <geom type="cylinder" size="0.08 0.015" pos="0 0 0.015" material="gold" class="visual"/>
      <geom type="capsule" size="0.014 0.16" pos="0 0 0.19" material="gold" class="visual"/>
      <geom type="ellipsoid" size="0.1 0.1 0.07" pos="0 0 0.42" material="gold" class="visual"/>
    </body>
    <body name="weight" mocap="true" pos="0 0 1.7">
      <geom type="cylinder" size="0.1 0.09" pos="0 0 0.09" material="gold" class="visual"/>
      <geom type="capsule" size="0.025" fromto="-0.06 0 0.2 0.06 0 0.2" material="gold" class="visual"/>
      <geom type="capsule" size="0.02" fromto="-0.06 0 0.2 -0.06 0 0.31" material="gold" class="visual"/>
    </body>
  </worldbody>
</mujoco>
