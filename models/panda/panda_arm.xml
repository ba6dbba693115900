<!-- Franka Emika Panda arm body tree (included by panda.xml and panda_elbow.xml).
     Kinematics: franka_description joint origins (= Craig DH of the Franka docs; docs/robots.md, Panda 'Kinematics').
     Inertials links 1-7: Gaz et al. 2019 feasible set p-hat (docs/robots.md, Panda 'Inertial parameters'), c1z = -0.04762
     (franka_ros); link0: franka_ros. Limits: docs/robots.md, Panda 'Limits'. -->
<mujoco>
  <body name="link0">
    <inertial pos="-0.041018 -0.00014 0.049974" mass="0.629769" fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
    <geom type="cylinder" size="0.08 0.07" pos="0 0 0.07" rgba="0.9 0.9 0.9 1"/>
    <body name="link1" pos="0 0 0.333">
      <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
      <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684" fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
      <geom fromto="0 0 -0.2 0 0 0"/>
      <body name="link2" euler="-1.5707963267948966 0 0">
        <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
        <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926" fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
        <geom fromto="0 0 0 0 -0.2 0"/>
        <body name="link3" pos="0 -0.316 0" euler="1.5707963267948966 0 0">
          <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
          <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604" fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
          <geom fromto="0 0 -0.12 0.0825 0 0"/>
          <body name="link4" pos="0.0825 0 0" euler="1.5707963267948966 0 0">
            <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
            <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
            <geom fromto="0 0 0 -0.0825 0.12 0"/>
            <body name="link5" pos="-0.0825 0.384 0" euler="-1.5707963267948966 0 0">
              <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
              <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
              <geom fromto="0 0 -0.26 0 0 0" size="0.05"/>
              <body name="link6" euler="1.5707963267948966 0 0">
                <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                <geom fromto="0 0 0 0.088 0 0" size="0.05"/>
                <body name="link7" pos="0.088 0 0" euler="1.5707963267948966 0 0">
                  <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                  <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                  <geom fromto="0 0 0 0 0 0.107" size="0.04"/>
                  <site name="flange" pos="0 0 0.107" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</mujoco>
