<!-- Franka Emika Panda, fixed base at the origin. -->
<mujoco model="panda">
  <include file="panda_common.xml"/>
  <worldbody>
    <include file="panda_arm.xml"/>
  </worldbody>
  <actuator>
    <include file="panda_actuators.xml"/>
  </actuator>
</mujoco>
