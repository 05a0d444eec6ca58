<!--
  Kinova MICO 6-DOF arm with the 3-finger hand (m1n6s300), built from primitives.

  Frames, axes, limits, masses and inertias follow Kinova's URDF (kinova-ros m1n6s300.xacro;
  docs/modelling.md, "Arm and hand"): every body below is the URDF child frame at
  (xyz, rpy) in its parent, rpy written as extrinsic XYZ Euler angles (eulerseq="XYZ"), and each
  joint turns about its local z axis. Joint angles are therefore Kinova's angles; the end-effector
  site matches Kinova's DH kinematics (tests/test_model.py checks it to 2 mm).

  Modelling choices (why):
  - Arm links are visual only (contype=conaffinity=0). Collisions are declared as explicit
    <pair>s in the scene (hand vs object, object vs table, fingertips vs table, finger vs finger),
    because MJX computes every candidate pair every step.
  - Finger segments collide as 4 spheres each along the segment (names <segment>, <segment>_1..3;
    the drawn capsule is <segment>_vis): the scene file says why.
  - The distal finger links are rigid (tip joint fixed at 0), as in dm_control's Jaco hand of the
    same family: one actuated hinge per finger, which the MICO's single motor per finger drives.
  - Wrist and hand use the listed masses (0.426 kg, 0.99 kg) with the listed inertias.
  - Arm bodies carry gravcomp="1": the real arm's controller compensates gravity, so a zero
    velocity command holds the pose.
  - Position servos track a joint target that the env moves by at most the joint's speed limit
    per control step (joint-velocity control); forcerange is the joint's effort limit.
    Large armature stands in for the reflected inertia of the harmonic drives and keeps the
    light fingers (10 g) stable at a 10 ms physics step. The fingers' 0.02 (was 0.002): when a
    pinch at low friction lost the cube, the freed finger snapped 10-19 mm into it within one
    10 ms step, the solver hit its iteration cap unconverged and threw the cube (invalid
    episodes); at 0.02 the C engine's invalid episodes of a trained lift policy at friction 0.3x
    fell from 19 to 2 of 6,000 and its success rose, at nominal friction unchanged
    (docs/research_log.md, 2026-12-24).
-->
<mujoco model="mico_m1n6s300">
  <compiler angle="radian" eulerseq="XYZ" autolimits="true"/>

  <default>
    <default class="mico">
      <joint axis="0 0 1" damping="1.0" armature="0.1"/>
      <geom contype="0" conaffinity="0" group="1" rgba="0.25 0.25 0.28 1"/>
      <default class="mico_wrist">
        <joint damping="0.5" armature="0.05"/>
      </default>
      <default class="mico_finger">
        <joint range="0 1.51" damping="0.05" armature="0.02"/>
        <geom type="sphere" group="3" rgba="0.15 0.15 0.15 1" friction="1.2 0.01 0.0001"/>
      </default>
      <default class="mico_visual">
        <geom contype="0" conaffinity="0" group="1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="mico_base" childclass="mico">
      <site name="base" pos="0 0 0" size="0.01" rgba="1 1 0 0.3" group="4"/>
      <inertial pos="0 0 0.1255" mass="0.46784" diaginertia="9.51e-4 9.51e-4 3.74e-4"/>
      <geom name="base_vis" type="capsule" fromto="0 0 0.02 0 0 0.137" size="0.0413"/>

      <body name="shoulder" pos="0 0 0.15675" euler="0 3.141592653589793 0" gravcomp="1">
        <joint name="joint_1" range="-6.283185307 6.283185307"/>
        <inertial pos="0 -0.002 -0.0605" mass="0.7477" diaginertia="1.52e-3 1.52e-3 5.98e-4"/>
        <geom name="shoulder_vis" type="capsule" fromto="0 0 -0.02 0 0 -0.12" size="0.0413"/>

        <body name="arm" pos="0 0.0016 -0.11875" euler="-1.5707963267948966 0 3.141592653589793" gravcomp="1">
          <joint name="joint_2" range="0.872664626 5.410520681"/>
          <inertial pos="0 -0.145 -0.0076" mass="0.85968" diaginertia="4.67e-3 3.87e-4 4.67e-3"/>
          <geom name="arm_vis" type="capsule" fromto="0 0 0 0 -0.29 0" size="0.04"/>

          <body name="forearm" pos="0 -0.290 0" euler="0 3.141592653589793 0" gravcomp="1">
            <joint name="joint_3" range="0.610865238 5.672320069"/>
            <inertial pos="0 0.0463 -0.0065" mass="0.606" diaginertia="3.84e-4 1.21e-4 3.84e-4"/>
            <geom name="forearm_vis" type="capsule" fromto="0 0 0 0 0.115 -0.008" size="0.034"/>

            <body name="wrist_1" pos="0 0.1231 -0.0086" euler="-1.5707963267948966 0 3.141592653589793" gravcomp="1">
              <joint name="joint_4" class="mico_wrist" range="-6.283185307 6.283185307"/>
              <inertial pos="0 -0.037 -0.0642" mass="0.426367" diaginertia="7.7e-5 7.7e-5 1.43e-4"/>
              <geom name="wrist_1_vis" type="capsule" fromto="0 0 0 0 -0.03 -0.055" size="0.0315"/>

              <body name="wrist_2" pos="0 -0.03703 -0.06414" euler="1.0471975511965976 0 3.141592653589793" gravcomp="1">
                <joint name="joint_5" class="mico_wrist" range="-6.283185307 6.283185307"/>
                <inertial pos="0 -0.037 -0.0642" mass="0.426367" diaginertia="7.7e-5 7.7e-5 1.43e-4"/>
                <geom name="wrist_2_vis" type="capsule" fromto="0 0 0 0 -0.03 -0.055" size="0.0315"/>

                <body name="hand" pos="0 -0.03703 -0.06414" euler="1.0471975511965976 0 3.141592653589793" gravcomp="1">
                  <joint name="joint_6" class="mico_wrist" range="-6.283185307 6.283185307"/>
                  <inertial pos="0 0 -0.06" mass="0.99" diaginertia="3.45e-4 3.45e-4 5.82e-4"/>
                  <geom name="hand_vis" type="capsule" fromto="0 0 -0.01 0 0 -0.085" size="0.036"/>
                  <!-- The palm face the cube can press against (collides through scene pairs). -->
                  <geom name="palm" type="box" pos="0 0 -0.106" size="0.026 0.03 0.011" group="3" rgba="0.2 0.2 0.22 1" friction="1.0 0.01 0.0001"/>
                  <site name="end_effector" pos="0 0 -0.16" euler="3.141592653589793 0 1.5707963267948966" size="0.008" rgba="1 0 0 0.5" group="4"/>
                  <!-- H_xyz, "where the object centre is desired to locate" (paper eq. 4): the highest
                       point on the hand axis (2 mm margin) where a 0.065 m cube fits between the open fingers (0.2 rad)
                       at every yaw (measured: first finger contact at cube centre z -0.1675..-0.176; the
                       largest training cube, +5 %, needs -0.180 at its worst yaw, so it may touch by 2 mm).
                       Closing from there lifts the cube at every yaw and holds its centre 1.5-4.5 cm
                       from H, off-axis (the two-finger side pushes it toward the lone finger). Until 2026-12-14 H was at z -0.148,
                       1.9-2.8 cm above where the open hand first touches the cube: reaching H meant
                       pressing the cube into the table, the plateau the gated terms paid for. -->
                  <site name="grasp_point" pos="0 0 -0.178" size="0.008" rgba="0 0 1 0.5" group="4"/>

                  <body name="finger_1" pos="0.00279 0.03126 -0.11467" euler="-1.70479 0.64761 1.67317" gravcomp="1">
                    <joint name="finger_joint_1" class="mico_finger"/>
                    <inertial pos="0.022 0 0" mass="0.01" diaginertia="7.9e-7 7.9e-7 8e-8"/>
                    <geom name="finger_prox_1_vis" class="mico_visual" type="capsule" fromto="0 0 0 0.044 -0.003 0" size="0.0105" rgba="0.15 0.15 0.15 1"/>
                    <geom name="finger_prox_1" class="mico_finger" pos="0 0 0" size="0.0105"/>
                    <geom name="finger_prox_1_1" class="mico_finger" pos="0.0146667 -0.001 0" size="0.0105"/>
                    <geom name="finger_prox_1_2" class="mico_finger" pos="0.0293333 -0.002 0" size="0.0105"/>
                    <geom name="finger_prox_1_3" class="mico_finger" pos="0.044 -0.003 0" size="0.0105"/>
                    <body name="finger_tip_1" pos="0.044 -0.003 0" gravcomp="1">
                      <inertial pos="0.022 0 0" mass="0.01" diaginertia="7.9e-7 7.9e-7 8e-8"/>
                      <geom name="finger_dist_1_vis" class="mico_visual" type="capsule" fromto="0.002 0 0 0.034 0 0" size="0.0100" rgba="0.15 0.15 0.15 1"/>
                      <geom name="finger_dist_1" class="mico_finger" pos="0.002 0 0" size="0.0100"/>
                      <geom name="finger_dist_1_1" class="mico_finger" pos="0.0126667 0 0" size="0.0100"/>
                      <geom name="finger_dist_1_2" class="mico_finger" pos="0.0233333 0 0" size="0.0100"/>
                      <geom name="finger_dist_1_3" class="mico_finger" pos="0.034 0 0" size="0.0100"/>
                    </body>
                  </body>
                  <body name="finger_2" pos="0.02226 -0.02707 -0.11482" euler="-1.5707963267948966 0.64926 -1.38614" gravcomp="1">
                    <joint name="finger_joint_2" class="mico_finger"/>
                    <inertial pos="0.022 0 0" mass="0.01" diaginertia="7.9e-7 7.9e-7 8e-8"/>
                    <geom name="finger_prox_2_vis" class="mico_visual" type="capsule" fromto="0 0 0 0.044 -0.003 0" size="0.0105" rgba="0.15 0.15 0.15 1"/>
                    <geom name="finger_prox_2" class="mico_finger" pos="0 0 0" size="0.0105"/>
                    <geom name="finger_prox_2_1" class="mico_finger" pos="0.0146667 -0.001 0" size="0.0105"/>
                    <geom name="finger_prox_2_2" class="mico_finger" pos="0.0293333 -0.002 0" size="0.0105"/>
                    <geom name="finger_prox_2_3" class="mico_finger" pos="0.044 -0.003 0" size="0.0105"/>
                    <body name="finger_tip_2" pos="0.044 -0.003 0" gravcomp="1">
                      <inertial pos="0.022 0 0" mass="0.01" diaginertia="7.9e-7 7.9e-7 8e-8"/>
                      <geom name="finger_dist_2_vis" class="mico_visual" type="capsule" fromto="0.002 0 0 0.034 0 0" size="0.0100" rgba="0.15 0.15 0.15 1"/>
                      <geom name="finger_dist_2" class="mico_finger" pos="0.002 0 0" size="0.0100"/>
                      <geom name="finger_dist_2_1" class="mico_finger" pos="0.0126667 0 0" size="0.0100"/>
                      <geom name="finger_dist_2_2" class="mico_finger" pos="0.0233333 0 0" size="0.0100"/>
                      <geom name="finger_dist_2_3" class="mico_finger" pos="0.034 0 0" size="0.0100"/>
                    </body>
                  </body>
                  <body name="finger_3" pos="-0.02226 -0.02707 -0.11482" euler="-1.5707963267948966 0.64926 -1.75545" gravcomp="1">
                    <joint name="finger_joint_3" class="mico_finger"/>
                    <inertial pos="0.022 0 0" mass="0.01" diaginertia="7.9e-7 7.9e-7 8e-8"/>
                    <geom name="finger_prox_3_vis" class="mico_visual" type="capsule" fromto="0 0 0 0.044 -0.003 0" size="0.0105" rgba="0.15 0.15 0.15 1"/>
                    <geom name="finger_prox_3" class="mico_finger" pos="0 0 0" size="0.0105"/>
                    <geom name="finger_prox_3_1" class="mico_finger" pos="0.0146667 -0.001 0" size="0.0105"/>
                    <geom name="finger_prox_3_2" class="mico_finger" pos="0.0293333 -0.002 0" size="0.0105"/>
                    <geom name="finger_prox_3_3" class="mico_finger" pos="0.044 -0.003 0" size="0.0105"/>
                    <body name="finger_tip_3" pos="0.044 -0.003 0" gravcomp="1">
                      <inertial pos="0.022 0 0" mass="0.01" diaginertia="7.9e-7 7.9e-7 8e-8"/>
                      <geom name="finger_dist_3_vis" class="mico_visual" type="capsule" fromto="0.002 0 0 0.034 0 0" size="0.0100" rgba="0.15 0.15 0.15 1"/>
                      <geom name="finger_dist_3" class="mico_finger" pos="0.002 0 0" size="0.0100"/>
                      <geom name="finger_dist_3_1" class="mico_finger" pos="0.0126667 0 0" size="0.0100"/>
                      <geom name="finger_dist_3_2" class="mico_finger" pos="0.0233333 0 0" size="0.0100"/>
                      <geom name="finger_dist_3_3" class="mico_finger" pos="0.034 0 0" size="0.0100"/>
                    </body>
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
    <!-- kp / forcerange per joint; the env moves ctrl (the target) at most max speed * dt. -->
    <position name="act_joint_1" joint="joint_1" kp="300" kv="10" forcerange="-40 40" ctrlrange="-6.283185307 6.283185307"/>
    <position name="act_joint_2" joint="joint_2" kp="600" kv="20" forcerange="-80 80" ctrlrange="0.872664626 5.410520681"/>
    <position name="act_joint_3" joint="joint_3" kp="300" kv="10" forcerange="-40 40" ctrlrange="0.610865238 5.672320069"/>
    <position name="act_joint_4" joint="joint_4" kp="100" kv="3" forcerange="-20 20" ctrlrange="-6.283185307 6.283185307"/>
    <position name="act_joint_5" joint="joint_5" kp="100" kv="3" forcerange="-20 20" ctrlrange="-6.283185307 6.283185307"/>
    <position name="act_joint_6" joint="joint_6" kp="100" kv="3" forcerange="-20 20" ctrlrange="-6.283185307 6.283185307"/>
    <position name="act_finger_1" joint="finger_joint_1" kp="8" kv="0.1" forcerange="-2 2" ctrlrange="0 1.9"/>
    <position name="act_finger_2" joint="finger_joint_2" kp="8" kv="0.1" forcerange="-2 2" ctrlrange="0 1.9"/>
    <position name="act_finger_3" joint="finger_joint_3" kp="8" kv="0.1" forcerange="-2 2" ctrlrange="0 1.9"/>
  </actuator>
</mujoco>
