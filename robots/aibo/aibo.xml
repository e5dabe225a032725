<!-- aibo-like 14-DoF quadruped for dfm_jax: primitives only, built for MJX.
  Geometry and joint ranges from the ERS-7 (Tekkotsu ERS-7.kin, Shared/ERS7Info.h), mass scaled to the ERS-1000's
  2.2 kg; masses, gains, armature and torque limits are estimates. Every number and its source: README.md.
  Joint names, order, ranges and signs must match dfm_jax/robot.py (tests/test_robot.py checks it).
  Frame: x forward, y left, z up. Floor, floor contact pairs, paw sensors and the keyframe live in scene.xml. -->
<mujoco model="aibo">
  <!-- Ranges below are in degrees as in ERS7Info.h; keyframes and qpos stay in radians. -->
  <compiler angle="degree" autolimits="true"/>

  <!-- 400 Hz physics (robot.SIM_DT); implicitfast integrates kv and joint damping implicitly, so few solver
    iterations suffice. Newton with 2 iterations and 5 line-search steps: measured in README.md. -->
  <option timestep="0.0025" integrator="implicitfast" solver="Newton" iterations="2" ls_iterations="5"/>

  <custom>
    <!-- Servo speed limits (rad/s) in robot.JOINT_NAMES order, ERS7Info.h (Sony-recommended max speeds).
      MuJoCo does not enforce them; the motion and RL code clip targets with robot.JOINT_SPEED_LIMIT. -->
    <numeric name="joint_speed_limit" size="14"
      data="4.87 5.28 5.28  4.87 5.28 5.28  4.87 5.28 5.28  4.87 5.28 5.28  3.19 10.06"/>
  </custom>

  <default>
    <!-- Nothing collides by default: contacts are only the explicit pairs below and in scene.xml, so MJX checks
      exactly those. -->
    <geom contype="0" conaffinity="0" condim="1" material="shell"/>
    <joint type="hinge" damping="0.01" armature="0.004"/>
    <position kp="5" kv="0.15" forcerange="-2 2" inheritrange="1"/>
    <!-- Contact time constant 0.01 s = 4 timesteps (default 0.02): a 2.2 kg robot sinks less than 1 mm standing
      and about 4 mm when a leg slams down, with 2 Newton iterations (README.md stress test). -->
    <pair solref="0.01 1"/>
    <default class="front_hip_pitch">
      <joint axis="0 -1 0" range="-115 130"/>
    </default>
    <default class="hind_hip_pitch">
      <joint axis="0 -1 0" range="-130 115"/>
    </default>
    <default class="hip_roll">
      <joint range="-10 88"/>
    </default>
    <default class="knee">
      <joint range="-25 122"/>
    </default>
    <default class="thigh">
      <geom type="capsule" size="0.012" mass="0.08"/>
    </default>
    <default class="shank">
      <geom type="capsule" size="0.0095" mass="0.04"/>
    </default>
    <default class="foot">
      <!-- BallOfFootRadius = 23.433 mm / 2 (ERS7Info.h). -->
      <geom type="sphere" size="0.0117" mass="0.01" material="paw"/>
    </default>
    <default class="head_joint">
      <joint armature="0.001"/>
      <position kp="2" kv="0.05" forcerange="-0.6 0.6"/>
    </default>
  </default>

  <asset>
    <material name="shell" rgba="0.85 0.85 0.88 1"/>
    <material name="paw" rgba="0.15 0.15 0.15 1"/>
    <material name="visor" rgba="0.1 0.1 0.12 1"/>
  </asset>

  <worldbody>
    <body name="trunk" pos="0 0 0.130">
      <freejoint name="root"/>
      <!-- 0.24 m long in all (ERS-1000 ~0.30 m with head), 0.09 m thick; holds battery and boards (1.30 kg). -->
      <geom name="trunk" type="capsule" fromto="-0.075 0 0 0.075 0 0" size="0.045" mass="1.30"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <body name="FL_hip" pos="0.065 0.0625 0">
        <inertial pos="0 0 0" mass="0.04" diaginertia="6.4e-6 6.4e-6 6.4e-6"/>
        <joint name="FL_hip_pitch" class="front_hip_pitch"/>
        <body name="FL_thigh">
          <joint name="FL_hip_roll" class="hip_roll" axis="1 0 0"/>
          <geom name="FL_thigh" class="thigh" fromto="0 0.009 0 0 0.009 -0.0695"/>
          <body name="FL_shank" pos="0 0.009 -0.0695">
            <joint name="FL_knee" class="knee" axis="0 -1 0"/>
            <geom name="FL_shank" class="shank" fromto="0 0 0 0 0 -0.06543"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.06543"/>
          </body>
        </body>
      </body>
      <body name="FR_hip" pos="0.065 -0.0625 0">
        <inertial pos="0 0 0" mass="0.04" diaginertia="6.4e-6 6.4e-6 6.4e-6"/>
        <joint name="FR_hip_pitch" class="front_hip_pitch"/>
        <body name="FR_thigh">
          <joint name="FR_hip_roll" class="hip_roll" axis="-1 0 0"/>
          <geom name="FR_thigh" class="thigh" fromto="0 -0.009 0 0 -0.009 -0.0695"/>
          <body name="FR_shank" pos="0 -0.009 -0.0695">
            <joint name="FR_knee" class="knee" axis="0 -1 0"/>
            <geom name="FR_shank" class="shank" fromto="0 0 0 0 0 -0.06543"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.06543"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.065 0.0625 0">
        <inertial pos="0 0 0" mass="0.04" diaginertia="6.4e-6 6.4e-6 6.4e-6"/>
        <joint name="RL_hip_pitch" class="hind_hip_pitch"/>
        <body name="RL_thigh">
          <joint name="RL_hip_roll" class="hip_roll" axis="1 0 0"/>
          <geom name="RL_thigh" class="thigh" fromto="0 0.009 0 0 0.009 -0.0695"/>
          <body name="RL_shank" pos="0 0.009 -0.0695">
            <joint name="RL_knee" class="knee" axis="0 1 0"/>
            <geom name="RL_shank" class="shank" fromto="0 0 0 0 0 -0.06765"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.06765"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.065 -0.0625 0">
        <inertial pos="0 0 0" mass="0.04" diaginertia="6.4e-6 6.4e-6 6.4e-6"/>
        <joint name="RR_hip_pitch" class="hind_hip_pitch"/>
        <body name="RR_thigh">
          <joint name="RR_hip_roll" class="hip_roll" axis="-1 0 0"/>
          <geom name="RR_thigh" class="thigh" fromto="0 -0.009 0 0 -0.009 -0.0695"/>
          <body name="RR_shank" pos="0 -0.009 -0.0695">
            <joint name="RR_knee" class="knee" axis="0 1 0"/>
            <geom name="RR_shank" class="shank" fromto="0 0 0 0 0 -0.06765"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.06765"/>
          </body>
        </body>
      </body>
      <!-- Head after the legs so that qpos[7:] and qvel[6:] follow robot.JOINT_NAMES. -->
      <body name="neck" pos="0.0675 0 0.0195">
        <joint name="head_pitch" class="head_joint" axis="0 -1 0" range="-75 45"/>
        <geom name="neck" type="capsule" fromto="0 0 0 0 0 0.05" size="0.015" mass="0.07"/>
        <body name="head" pos="0 0 0.05">
          <joint name="head_yaw" class="head_joint" axis="0 0 1" range="-88 88"/>
          <geom name="head" type="sphere" pos="0.02 0 0.03" size="0.05" mass="0.15"/>
          <site name="head_camera" pos="0.07 0 0.03" size="0.008"/>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- Self-collision pairs for the n_c penalty (DFM Table III). Left and right legs cannot reach each other
      (hip roll stops at -10 deg), nor can hind legs reach the head, so only same-side front/hind leg pairs and
      head/front-leg pairs are listed. condim 1: they only need to push apart. -->
    <pair name="selfcol_FL_RL_thigh_thigh" geom1="FL_thigh" geom2="RL_thigh" condim="1"/>
    <pair name="selfcol_FL_RL_thigh_shank" geom1="FL_thigh" geom2="RL_shank" condim="1"/>
    <pair name="selfcol_FL_RL_shank_thigh" geom1="FL_shank" geom2="RL_thigh" condim="1"/>
    <pair name="selfcol_FL_RL_shank_shank" geom1="FL_shank" geom2="RL_shank" condim="1"/>
    <pair name="selfcol_FR_RR_thigh_thigh" geom1="FR_thigh" geom2="RR_thigh" condim="1"/>
    <pair name="selfcol_FR_RR_thigh_shank" geom1="FR_thigh" geom2="RR_shank" condim="1"/>
    <pair name="selfcol_FR_RR_shank_thigh" geom1="FR_shank" geom2="RR_thigh" condim="1"/>
    <pair name="selfcol_FR_RR_shank_shank" geom1="FR_shank" geom2="RR_shank" condim="1"/>
    <pair name="selfcol_head_FL_thigh" geom1="head" geom2="FL_thigh" condim="1"/>
    <pair name="selfcol_head_FL_shank" geom1="head" geom2="FL_shank" condim="1"/>
    <pair name="selfcol_head_FR_thigh" geom1="head" geom2="FR_thigh" condim="1"/>
    <pair name="selfcol_head_FR_shank" geom1="head" geom2="FR_shank" condim="1"/>
  </contact>

  <actuator>
    <!-- Position servos named like their joints, in robot.JOINT_NAMES order; ctrlrange = joint range. -->
    <position name="FL_hip_pitch" joint="FL_hip_pitch"/>
    <position name="FL_hip_roll" joint="FL_hip_roll"/>
    <position name="FL_knee" joint="FL_knee"/>
    <position name="FR_hip_pitch" joint="FR_hip_pitch"/>
    <position name="FR_hip_roll" joint="FR_hip_roll"/>
    <position name="FR_knee" joint="FR_knee"/>
    <position name="RL_hip_pitch" joint="RL_hip_pitch"/>
    <position name="RL_hip_roll" joint="RL_hip_roll"/>
    <position name="RL_knee" joint="RL_knee"/>
    <position name="RR_hip_pitch" joint="RR_hip_pitch"/>
    <position name="RR_hip_roll" joint="RR_hip_roll"/>
    <position name="RR_knee" joint="RR_knee"/>
    <position name="head_pitch" joint="head_pitch" class="head_joint"/>
    <position name="head_yaw" joint="head_yaw" class="head_joint"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <velocimeter name="imu_vel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <framezaxis name="imu_zaxis" objtype="site" objname="imu"/>
    <framelinvel name="FL_foot_vel" objtype="geom" objname="FL_foot"/>
    <framelinvel name="FR_foot_vel" objtype="geom" objname="FR_foot"/>
    <framelinvel name="RL_foot_vel" objtype="geom" objname="RL_foot"/>
    <framelinvel name="RR_foot_vel" objtype="geom" objname="RR_foot"/>
    <!-- One sensor per self-collision pair, named like the pair: the number of contacts in it; n_c (DFM Table III)
      is their sum. Contact sensors are MJX's public way to read contacts. -->
    <contact name="selfcol_FL_RL_thigh_thigh" geom1="FL_thigh" geom2="RL_thigh" data="found" num="1"/>
    <contact name="selfcol_FL_RL_thigh_shank" geom1="FL_thigh" geom2="RL_shank" data="found" num="1"/>
    <contact name="selfcol_FL_RL_shank_thigh" geom1="FL_shank" geom2="RL_thigh" data="found" num="1"/>
    <contact name="selfcol_FL_RL_shank_shank" geom1="FL_shank" geom2="RL_shank" data="found" num="1"/>
    <contact name="selfcol_FR_RR_thigh_thigh" geom1="FR_thigh" geom2="RR_thigh" data="found" num="1"/>
    <contact name="selfcol_FR_RR_thigh_shank" geom1="FR_thigh" geom2="RR_shank" data="found" num="1"/>
    <contact name="selfcol_FR_RR_shank_thigh" geom1="FR_shank" geom2="RR_thigh" data="found" num="1"/>
    <contact name="selfcol_FR_RR_shank_shank" geom1="FR_shank" geom2="RR_shank" data="found" num="1"/>
    <contact name="selfcol_head_FL_thigh" geom1="head" geom2="FL_thigh" data="found" num="1"/>
    <contact name="selfcol_head_FL_shank" geom1="head" geom2="FL_shank" data="found" num="1"/>
    <contact name="selfcol_head_FR_thigh" geom1="head" geom2="FR_thigh" data="found" num="1"/>
    <contact name="selfcol_head_FR_shank" geom1="head" geom2="FR_shank" data="found" num="1"/>
  </sensor>
</mujoco>
