<!-- KUKA LWR-4 (7 DOF). Kinematics: CentroEPiaggio kuka-lwr URDF joint origins/axes (= the standard DH
     table of docs/robots.md, KUKA LWR-4 'Kinematics'; flange 1.1785 m above the base at q = 0). Limits: docs/robots.md,
     KUKA LWR-4 'Limits'. Inertials: FloBaRoID kuka_lwr4.urdf, used as published (docs/robots.md, KUKA LWR-4 'Inertial
     parameters'). See README.md. -->
<mujoco model="lwr4">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <joint armature="0.1" damping="1.0"/>
    <geom type="capsule" size="0.06" rgba="1 0.49 0 1" contype="0" conaffinity="0"/>
    <motor ctrllimited="true"/>
  </default>
  <worldbody>
    <body name="base">
      <inertial pos="0 0 0.055" mass="1.6" diaginertia="0.00305333333333 0.00288 0.00305333333333"/>
      <geom type="cylinder" size="0.07 0.055" pos="0 0 0.055" rgba="0.3 0.3 0.3 1"/>
      <body name="link1" pos="0 0 0.11">
        <joint name="a1" axis="0 0 1" range="-2.96705972839 2.96705972839"/>
        <inertial pos="0 -0.06 0.13" mass="2.7" diaginertia="0.01845 0.00405 0.01602"/>
        <geom fromto="0 0 0 0 0 0.2005"/>
        <body name="link2" pos="0 0 0.2005">
          <joint name="a2" axis="0 -1 0" range="-2.09439510239 2.09439510239"/>
          <inertial pos="0 0.06 0.07" mass="2.7" diaginertia="0.01845 0.00405 0.01602"/>
          <geom fromto="0 0 0 0 0 0.2"/>
          <body name="link3" pos="0 0 0.2">
            <joint name="e1" axis="0 0 1" range="-2.96705972839 2.96705972839"/>
            <inertial pos="0 0.06 0.13" mass="2.7" diaginertia="0.01845 0.00405 0.01602"/>
            <geom fromto="0 0 0 0 0 0.2"/>
            <body name="link4" pos="0 0 0.2">
              <joint name="a3" axis="0 1 0" range="-2.09439510239 2.09439510239"/>
              <inertial pos="0 -0.06 0.07" mass="2.7" diaginertia="0.01845 0.00405 0.01602"/>
              <geom fromto="0 0 0 0 0 0.2"/>
              <body name="link5" pos="0 0 0.2">
                <joint name="a4" axis="0 0 1" range="-2.96705972839 2.96705972839"/>
                <inertial pos="0 0 0.124" mass="1.7" diaginertia="0.0107530666667 0.00255 0.00922306666667"/>
                <geom fromto="0 0 0 0 0 0.19" size="0.05"/>
                <body name="link6" pos="0 0 0.19">
                  <joint name="a5" axis="0 -1 0" range="-2.09439510239 2.09439510239"/>
                  <inertial pos="0 0 0.0625" mass="1.6" diaginertia="0.00416666666667 0.00416666666667 0.00416666666667"/>
                  <geom fromto="0 0 0 0 0 0.078" size="0.045"/>
                  <body name="link7" pos="0 0 0.078">
                    <joint name="a6" axis="0 0 1" range="-2.96705972839 2.96705972839"/>
                    <inertial pos="0 0 0" mass="0.3" diaginertia="0.05 0.05 0.05"/>
                    <geom type="cylinder" size="0.04 0.0125" pos="0 0 -0.0125" rgba="0.2 0.2 0.2 1"/>
                    <site name="flange" pos="0 0 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="a1" joint="a1" ctrlrange="-176 176"/>
    <motor name="a2" joint="a2" ctrlrange="-176 176"/>
    <motor name="e1" joint="e1" ctrlrange="-100 100"/>
    <motor name="a3" joint="a3" ctrlrange="-100 100"/>
    <motor name="a4" joint="a4" ctrlrange="-100 100"/>
    <motor name="a5" joint="a5" ctrlrange="-38 38"/>
    <motor name="a6" joint="a6" ctrlrange="-38 38"/>
  </actuator>
</mujoco>
