<!-- Torque motors with the Panda's torque limits (docs/robots.md, Panda 'Limits'). -->
<mujoco>
  <motor name="joint1" joint="joint1" ctrlrange="-87 87"/>
  <motor name="joint2" joint="joint2" ctrlrange="-87 87"/>
  <motor name="joint3" joint="joint3" ctrlrange="-87 87"/>
  <motor name="joint4" joint="joint4" ctrlrange="-87 87"/>
  <motor name="joint5" joint="joint5" ctrlrange="-12 12"/>
  <motor name="joint6" joint="joint6" ctrlrange="-12 12"/>
  <motor name="joint7" joint="joint7" ctrlrange="-12 12"/>
</mujoco>
