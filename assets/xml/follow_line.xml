<!-- Follow the line: a large room with a three-leg striped band on the floor and a flag at its end.
     The band's legs are visual planes resized and moved at every reset to the sampled path. -->
<mujoco model="follow_line">
  <include file="common.xml"/>
  <include file="robot.xml"/>
  <include file="flag.xml"/>
  <worldbody>
    <geom name="band_0" type="plane" size="1 1 10" pos="0 0 0.003" material="hazard" class="visual"/>
    <geom name="band_1" type="plane" size="1 1 10" pos="0 0 0.003" material="hazard" class="visual"/>
    <geom name="band_2" type="plane" size="1 1 10" pos="0 0 0.003" material="hazard" class="visual"/>
  </worldbody>
</mujoco>
