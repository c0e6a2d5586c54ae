<!-- Eat all disks: a huge room (30-40 m a side) with three black disks of 1.5 m radius on the floor.
     Disks are visual only; eating is a distance test in the task. -->
<mujoco model="eat_all_disks">
  <include file="common.xml"/>
  <include file="robot.xml"/>
  <worldbody>
    <body name="disk_0" mocap="true" pos="5 0 0">
      <geom name="disk_0" type="cylinder" size="1.5 0.004" pos="0 0 0.006" material="disk" class="visual"/>
    </body>
    <body name="disk_1" mocap="true" pos="0 5 0">
      <geom name="disk_1" type="cylinder" size="1.5 0.004" pos="0 0 0.006" material="disk" class="visual"/>
    </body>
    <body name="disk_2" mocap="true" pos="-5 0 0">
      <geom name="disk_2" type="cylinder" size="1.5 0.004" pos="0 0 0.006" material="disk" class="visual"/>
    </body>
  </worldbody>
</mujoco>
