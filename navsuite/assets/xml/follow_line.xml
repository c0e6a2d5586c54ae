<!-- Follow the line: a large room with a three-leg striped band on the floor and a flag at its end.
     The stripes are the floor's own texture (the task gives the floor the "hazard" material), so
     they are fixed in world coordinates and run on unbroken from one leg to the next. Thin
     floor-coloured visual boxes, moved and resized at every reset, cover the floor outside the
     band. Textured boxes would not do for the band itself: MuJoCo anchors a box's texture at one
     of the box's corners, so the stripes would follow the layout (every layout whose first leg runs
     along y showed the same stripes at its first corner). Boxes rather than planes for the covers:
     a render context builds a plane's geometry once, from its size when the context is made, so a
     plane resized later is drawn with the first episode's shape. A box is a unit mesh scaled at
     draw time. -->
<mujoco model="follow_line">
  <include file="common.xml"/>
  <include file="robot.xml"/>
  <include file="flag.xml"/>
  <worldbody>
    <geom name="cover_0" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
    <geom name="cover_1" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
    <geom name="cover_2" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
    <geom name="cover_3" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
    <geom name="cover_4" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
    <geom name="cover_5" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
    <geom name="cover_6" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
    <geom name="cover_7" type="box" size="1 1 0.001" pos="0 0 -1" material="floor" class="visual"/>
  </worldbody>
</mujoco>
