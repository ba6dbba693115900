<!-- Franka Emika Panda holding the wrist of an adult forearm+hand (rehabilitation stretching).
     Body: male, 75 kg, 1.75 m (docs/robots.md, 'Body segment parameters': de Leva 1996 ratios, Winter lengths): forearm 0.2555 m,
     forearm+hand 1.672 kg, COM 0.1735 m from the elbow, I_COM = 0.0217 (flexion), 0.0207 (transverse),
     0.0017 (longitudinal) kg m^2. Elbow: hinge at a fixed point (upper arm resting on a support), flexion
     0..2.53 rad (docs/robots.md, 'Elbow joint'), passive stiffness 1 Nm/rad about 1.31 rad (75 deg) and damping
     0.25 Nms/rad (docs/robots.md, 'Elbow joint': a relaxed healthy elbow). The elbow is placed so that at the Panda home pose
     q = (0, 0.2, 0, -2.0, 0, 2.2, 0.785) the flange is at the wrist with the elbow flexed 1 rad.
     The flange holds the wrist through a ball-joint cuff: a `connect` equality constraint. -->
<mujoco model="panda_elbow">
  <include file="../panda/panda_common.xml"/>
  <worldbody>
    <include file="../panda/panda_arm.xml"/>
    <body name="upper_arm_support" pos="0.7287 0 0.145">
      <geom type="box" size="0.12 0.05 0.02" pos="0.12 0 -0.06" rgba="0.5 0.5 0.6 1"/>
      <geom type="capsule" fromto="0 0 0 0.28 0 -0.02" size="0.045" rgba="0.9 0.75 0.65 1"/>
      <body name="forearm">
        <joint name="elbow" axis="0 1 0" range="0 2.53" stiffness="1.0" springref="1.31" damping="0.25" armature="0"/>
        <inertial pos="-0.1735 0 0" mass="1.672" diaginertia="0.0017 0.0217 0.0207"/>
        <geom type="capsule" fromto="0 0 0 -0.2555 0 0" size="0.035" rgba="0.9 0.75 0.65 1"/>
        <geom type="capsule" fromto="-0.2555 0 0 -0.37 0 0" size="0.025" rgba="0.9 0.75 0.65 1"/>
        <site name="wrist" pos="-0.2555 0 0" size="0.012"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <connect name="wrist_cuff" site1="flange" site2="wrist"/>
  </equality>
  <actuator>
    <include file="../panda/panda_actuators.xml"/>
  </actuator>
</mujoco>
