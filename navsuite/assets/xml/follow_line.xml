<!-- Follow the line: a large room with a three-leg striped band on the floor and a flag at its end.
     The band's legs are thin visual boxes resized and moved at every reset to the sampled path.
     Not planes: MuJoCo's render context builds a plane's geometry once, from its size when the
     context is made, so a plane resized later is drawn with the first episode's shape. A box is a
     unit mesh scaled at draw time. -->
<mujoco model="follow_line">
  <include file="common.xml"/>
  <include file="robot.xml"/>
  <include file="flag.xml"/>
  <worldbody>
    <geom name="band_0" type="box" size="1 1 0.001" pos="0 0 0.003" material="hazard" class="visual"/>
    <geom name="band_1" type="box" size="1 1 0.001" pos="0 0 0.003" material="hazard" class="visual"/>
    <geom name="band_2" type="box" size="1 1 0.001" pos="0 0 0.003" material="hazard" class="visual"/>
  </worldbody>
</mujoco>
