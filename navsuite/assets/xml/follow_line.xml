<!-- Follow the line: a large room with a three-leg band of chevrons on the floor and a flag at its end.
     The band's legs are thin visual boxes on mocap bodies, moved, turned and resized at every reset
     to the sampled path. Each box's x axis runs along its leg toward the flag, because MuJoCo
     anchors a box's texture to the box: so the chevrons lie along every leg and start where it
     starts, as on MASH's decals (boxes left unturned put the stripes at a place that depended on
     which way the leg ran). Mocap bodies, because a world geom's orientation set at run time is
     not drawn. Boxes, not planes: MuJoCo's render context builds a plane's geometry once, from its
     size when the context is made, so a plane resized later is drawn with the first episode's
     shape. A box is a unit mesh scaled at draw time. -->
<mujoco model="follow_line">
  <include file="common.xml"/>
  <include file="robot.xml"/>
  <include file="flag.xml"/>
  <asset>
    <!-- texrepeat: texuniform repeats per 2 m, so 0.3448 spans one 64-pixel tile over 5.8 m. -->
    <texture name="hazard" type="2d" file="textures/hazard_stripes.png"/>
    <material name="hazard" texture="hazard" texuniform="true" texrepeat="0.3448 0.3448" specular="0"/>
  </asset>
  <worldbody>
    <body name="band_0" mocap="true" pos="0 0 0.003">
      <geom name="band_0" type="box" size="1 1 0.001" material="hazard" class="visual"/>
    </body>
    <body name="band_1" mocap="true" pos="0 0 0.003">
      <geom name="band_1" type="box" size="1 1 0.001" material="hazard" class="visual"/>
    </body>
    <body name="band_2" mocap="true" pos="0 0 0.003">
      <geom name="band_2" type="box" size="1 1 0.001" material="hazard" class="visual"/>
    </body>
  </worldbody>
</mujoco>
