<!-- A flag: a grey pole 2 m tall with a red cloth near the top. Visual only: reaching it is a
     distance test in the task, as MASH's trigger volume is. -->
<mujoco>
  <worldbody>
    <body name="flag" mocap="true" pos="3 0 0">
      <geom name="flag_pole" type="cylinder" size="0.03 1.0" pos="0 0 1.0" material="pole" class="visual"/>
      <geom name="flag_cloth" type="box" size="0.27 0.01 0.18" pos="0.27 0 1.78" rgba="0.83 0.39 0.29 1" class="visual"/>
    </body>
  </worldbody>
</mujoco>
