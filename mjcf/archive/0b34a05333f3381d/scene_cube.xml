<!--
  Table, cube and the MICO arm mounted on the table top (z = 0): the scene of all three tasks.

  Collision (why): every geom has contype=conaffinity=0 and only the explicit <pair>s below
  collide, so MJX computes a fixed, small set of contact slots (38) instead of every candidate:
    palm box vs cube (box-box, 4 slots), 24 finger spheres vs cube (1 each), cube vs table plane
    (4), 3 fingertip spheres vs table (1 each), 3 fingertip pairs (1 each).
  Fingers collide as spheres (why): each finger segment is 4 overlapping spheres of its capsule's
  radius along its capsule's segment (the capsule itself is drawn, not collided). MJX's and the C
  engine's capsule-box colliders place different contacts, and MJX-trained grasps dropped the cube
  in the C engine (scripted relocation 92 % in MJX, 62 % in C; 2026-12-21/22); a sphere-box contact
  is one point both engines compute alike, and with spheres the scripted expert's episodes end the
  same way in both (benchmarks/results/engine_agreement_cpu.json, docs/modelling.md).
  The cube's mass and inertia, and its size, are re-sampled per episode by the env through the
  MJX model fields (geom_size, body_mass, body_inertia, body_invweight0, geom_rbound).

  Hand-cube contacts (why): solimp 0.95-0.99 over 1 mm (MuJoCo's default 0.9-0.95): a squeezed
  cube sank 8 mm into the finger spheres and 6-7 of 16 scripted 2 s holds dropped it, in both
  engines; with this impedance it sinks 5.7 mm, moves under 1 mm (median) and none drops, in both
  engines alike.

  Solver (why): Newton with 8 iterations / 8 line-search iterations: with 4, the unconverged
  contact forces left a torque on the squeezed cube that spun it past the env's speed limit at
  low friction (invalid episodes; docs/research_log.md, physics_failures); pyramidal cone, because
  elliptic + impratio 10 diverged on CPU MuJoCo at these iteration counts, and policies trained
  in MJX must behave the same in CPU MuJoCo. Finger-cube friction 1.5 with the hand's 2 N m per
  finger (about 25 N at the tips) keeps slip small; implicitfast integrates the servo damping.
-->
<mujoco model="mico_cube_scene">
  <include file="mico_m1n6s300.xml"/>

  <option timestep="0.01" iterations="8" ls_iterations="8" solver="Newton" cone="pyramidal" integrator="implicitfast"/>
  <size memory="8M"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.5 0.45" rgb2="0.5 0.45 0.4" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="8 8" reflectance="0.05"/>
  </asset>

  <worldbody>
    <light pos="0 -0.5 1.5" dir="0 0.3 -1" diffuse="0.8 0.8 0.8"/>
    <camera name="front" pos="0.0 -1.3 0.55" xyaxes="1 0 0 0 0.35 0.94"/>
    <camera name="side" pos="1.0 -0.45 0.45" xyaxes="0 1 0 -0.35 0 0.94"/>

    <geom name="table" type="plane" size="1 1 0.01" pos="0 0 0" material="table" contype="0" conaffinity="0" friction="0.8 0.005 0.0001"/>
    <geom name="table_apron" type="box" pos="0 0 -0.03" size="1 1 0.028" rgba="0.4 0.33 0.28 1" contype="0" conaffinity="0"/>

    <body name="object" pos="0 -0.4 0.0325">
      <freejoint name="object_free"/>
      <geom name="object" type="box" size="0.0325 0.0325 0.0325" mass="0.1" rgba="0.85 0.2 0.2 1" contype="0" conaffinity="0" friction="1.0 0.01 0.0001"/>
      <!-- Yaw marker on the cube's +x face (visual only; drawn at the training size). -->
      <geom name="object_marker" type="box" pos="0.0325 0 0" size="0.001 0.012 0.012" rgba="1 1 1 1" contype="0" conaffinity="0" group="1" mass="0"/>
      <site name="object_center" pos="0 0 0" size="0.004" rgba="1 1 1 0.5" group="4"/>
    </body>

    <!-- Targets: non-colliding markers moved per env through mocap_pos / mocap_quat. -->
    <body name="target" mocap="true" pos="0 -0.4 0.1">
      <site name="target" type="box" size="0.0325 0.0325 0.0325" rgba="0.2 0.85 0.2 0.25"/>
      <site name="target_marker" type="box" pos="0.0325 0 0" size="0.001 0.012 0.012" rgba="1 1 1 0.4"/>
    </body>
  </worldbody>

  <contact>
    <pair name="palm_object" geom1="palm" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_1_object" geom1="finger_prox_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_1_object_1" geom1="finger_prox_1_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_1_object_2" geom1="finger_prox_1_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_1_object_3" geom1="finger_prox_1_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_2_object" geom1="finger_prox_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_2_object_1" geom1="finger_prox_2_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_2_object_2" geom1="finger_prox_2_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_2_object_3" geom1="finger_prox_2_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_3_object" geom1="finger_prox_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_3_object_1" geom1="finger_prox_3_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_3_object_2" geom1="finger_prox_3_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="prox_3_object_3" geom1="finger_prox_3_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_1_object" geom1="finger_dist_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_1_object_1" geom1="finger_dist_1_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_1_object_2" geom1="finger_dist_1_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_1_object_3" geom1="finger_dist_1_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_2_object" geom1="finger_dist_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_2_object_1" geom1="finger_dist_2_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_2_object_2" geom1="finger_dist_2_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_2_object_3" geom1="finger_dist_2_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_3_object" geom1="finger_dist_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_3_object_1" geom1="finger_dist_3_1" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_3_object_2" geom1="finger_dist_3_2" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="dist_3_object_3" geom1="finger_dist_3_3" geom2="object" condim="3" solimp="0.95 0.99 0.001 0.5 2" friction="1.5 1.5 0.01 0.0001 0.0001"/>
    <pair name="object_table" geom1="table" geom2="object" condim="3" friction="0.8 0.8 0.005 0.0001 0.0001"/>
    <pair name="dist_1_table" geom1="table" geom2="finger_dist_1_3" condim="3" friction="0.8 0.8 0.005 0.0001 0.0001"/>
    <pair name="dist_2_table" geom1="table" geom2="finger_dist_2_3" condim="3" friction="0.8 0.8 0.005 0.0001 0.0001"/>
    <pair name="dist_3_table" geom1="table" geom2="finger_dist_3_3" condim="3" friction="0.8 0.8 0.005 0.0001 0.0001"/>
    <pair name="dist_1_dist_2" geom1="finger_dist_1_3" geom2="finger_dist_2_3" condim="3" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="dist_1_dist_3" geom1="finger_dist_1_3" geom2="finger_dist_3_3" condim="3" friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="dist_2_dist_3" geom1="finger_dist_2_3" geom2="finger_dist_3_3" condim="3" friction="0.5 0.5 0.005 0.0001 0.0001"/>
  </contact>
</mujoco>
