<!-- Reach the flag: one rectangular room (6-20 m a side, set at reset) with one flag. -->
<mujoco model="reach_flag">
  <include file="common.xml"/>
  <include file="robot.xml"/>
  <include file="flag.xml"/>
</mujoco>
