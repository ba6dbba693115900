<!-- Options, defaults (menagerie's armature 0.1 and damping 1; docs/robots.md, 'Choices common to all models') shared by the Panda models. -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <joint armature="0.1" damping="1.0"/>
    <geom type="capsule" size="0.06" rgba="0.95 0.95 0.95 1" contype="0" conaffinity="0"/>
    <motor ctrllimited="true"/>
  </default>
</mujoco>
