<!-- MIT Humanoid-like 18-DoF biped for dfm_jax: primitives only, built for MJX.
  Link lengths, total masses, motor torque and speed limits and rotor inertias from the public MIT Humanoid URDFs
  (FLD and pbrs-humanoid repositories, Chignoli et al. 2021); joint ranges, the mass split inside each limb, the
  straightened hip frames and the PD gains are estimates. Every number and its source: README.md.
  Joint names, order, ranges, gains and signs must match robot.json (tests/test_mit_humanoid.py checks it).
  Frame: x forward, y left, z up; trunk origin at the pelvis. Floor, floor pairs, foot and fall sensors and the
  keyframe live in scene.xml. -->
<mujoco model="mit_humanoid">
  <compiler angle="radian" autolimits="true"/>

  <!-- 200 Hz physics (robot.json sim_dt; FLD's sim dt 0.005), 2 substeps per 100 Hz control step. implicitfast
    integrates kv and joint damping implicitly, so the stiff servos stay stable with few solver iterations. -->
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="3" ls_iterations="5"/>

  <custom>
    <!-- Motor speed limits (rad/s) in robot.json joint order (humanoid_R_sf.urdf velocity limits). MuJoCo does not
      enforce them; the motion and RL code clip targets. -->
    <numeric name="joint_speed_limit" size="18"
      data="48 48 40 20 24  48 48 40 20 24  48 48 48 30  48 48 48 30"/>
  </custom>

  <default>
    <!-- Nothing collides by default: contacts are only the explicit pairs below and in scene.xml. -->
    <geom contype="0" conaffinity="0" condim="1" material="shell"/>
    <joint type="hinge" damping="0.1"/>
    <position inheritrange="1"/>
    <!-- Torque limits (forcerange) and rotor inertias (armature) per motor: humanoid_R_sf.urdf effort, pbrs-humanoid
      rotor_inertia; gains: README.md. -->
    <default class="hip_yaw">
      <joint range="-0.6 0.6" armature="0.01188"/>
      <position kp="160" kv="9" forcerange="-34 34"/>
    </default>
    <default class="hip_abad">
      <joint range="-0.4 0.8" armature="0.01188"/>
      <position kp="240" kv="12" forcerange="-34 34"/>
    </default>
    <default class="hip_pitch">
      <joint axis="0 -1 0" range="-1.2 1.8" armature="0.0198"/>
      <position kp="240" kv="12" forcerange="-72 72"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="0 2.6" armature="0.0792"/>
      <position kp="320" kv="15" forcerange="-144 144"/>
    </default>
    <default class="ankle">
      <joint axis="0 -1 0" range="-1.5 1.5" armature="0.04752"/>
      <position kp="240" kv="12" forcerange="-68 68"/>
    </default>
    <default class="shoulder_pitch">
      <joint axis="0 -1 0" range="-3 3" armature="0.01188"/>
      <position kp="40" kv="2" forcerange="-34 34"/>
    </default>
    <default class="shoulder_abad">
      <joint range="-0.3 3" armature="0.01188"/>
      <position kp="40" kv="2" forcerange="-34 34"/>
    </default>
    <default class="shoulder_yaw">
      <joint range="-1.5 1.5" armature="0.01188"/>
      <position kp="40" kv="2" forcerange="-34 34"/>
    </default>
    <default class="elbow">
      <joint axis="0 -1 0" range="0 2.6" armature="0.01188"/>
      <position kp="40" kv="2" forcerange="-55 55"/>
    </default>
    <default class="thigh">
      <geom type="capsule" fromto="0 0 0 0 0 -0.249" size="0.045" mass="2.1"/>
    </default>
    <default class="shank">
      <!-- Stops 0.0485 m above the ankle so that it stays off the floor in stance (knee and shin falls only). -->
      <geom type="capsule" fromto="0 0 0 0 0 -0.23" size="0.03" mass="0.9"/>
    </default>
    <default class="foot">
      <!-- A narrow line foot, 0.22 m heel to toe, sole 0.045 m below the ankle axis. -->
      <geom type="capsule" fromto="-0.06 0 -0.025 0.12 0 -0.025" size="0.02" mass="0.353" material="sole"/>
    </default>
    <default class="upper_arm">
      <geom type="capsule" fromto="0 0 0 0 0 -0.26" size="0.03" mass="1.0"/>
    </default>
    <default class="forearm">
      <!-- Forearm and hand in one capsule to the hand 0.27 m below the elbow. -->
      <geom type="capsule" fromto="0 0 0 0 0 -0.27" size="0.03" mass="0.745"/>
    </default>
  </default>

  <asset>
    <material name="shell" rgba="0.55 0.57 0.6 1"/>
    <material name="sole" rgba="0.15 0.15 0.15 1"/>
    <material name="visor" rgba="0.1 0.1 0.12 1"/>
  </asset>

  <worldbody>
    <body name="trunk" pos="0 0 0.659">
      <freejoint name="root"/>
      <!-- Torso collision box 0.15 x 0.30 x 0.35 m (humanoid_R_sf.urdf); base 7.954 kg with the head. -->
      <geom name="trunk" type="box" pos="0 0 0.16" size="0.075 0.15 0.175" mass="7.554"/>
      <geom name="head" type="sphere" pos="0 0 0.41" size="0.07" mass="0.4" material="visor"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <body name="left_hip_yaw_link" pos="0 0.082 -0.06">
        <inertial pos="0 0 -0.04" mass="0.75" diaginertia="0.0012 0.0012 0.0008"/>
        <joint name="left_hip_yaw" class="hip_yaw" axis="0 0 1"/>
        <body name="left_hip_abad_link" pos="0 0 -0.08">
          <inertial pos="0 0 0" mass="1.2" diaginertia="0.0018 0.0018 0.0018"/>
          <joint name="left_hip_abad" class="hip_abad" axis="1 0 0"/>
          <body name="left_thigh">
            <joint name="left_hip_pitch" class="hip_pitch"/>
            <geom name="left_thigh" class="thigh"/>
            <body name="left_shank" pos="0 0 -0.249">
              <joint name="left_knee" class="knee"/>
              <geom name="left_shank" class="shank"/>
              <body name="left_foot" pos="0 0 -0.2785">
                <joint name="left_ankle" class="ankle"/>
                <geom name="left_foot" class="foot"/>
                <site name="left_sole" pos="0.03 0 -0.045" size="0.01"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip_yaw_link" pos="0 -0.082 -0.06">
        <inertial pos="0 0 -0.04" mass="0.75" diaginertia="0.0012 0.0012 0.0008"/>
        <joint name="right_hip_yaw" class="hip_yaw" axis="0 0 -1"/>
        <body name="right_hip_abad_link" pos="0 0 -0.08">
          <inertial pos="0 0 0" mass="1.2" diaginertia="0.0018 0.0018 0.0018"/>
          <joint name="right_hip_abad" class="hip_abad" axis="-1 0 0"/>
          <body name="right_thigh">
            <joint name="right_hip_pitch" class="hip_pitch"/>
            <geom name="right_thigh" class="thigh"/>
            <body name="right_shank" pos="0 0 -0.249">
              <joint name="right_knee" class="knee"/>
              <geom name="right_shank" class="shank"/>
              <body name="right_foot" pos="0 0 -0.2785">
                <joint name="right_ankle" class="ankle"/>
                <geom name="right_foot" class="foot"/>
                <site name="right_sole" pos="0.03 0 -0.045" size="0.01"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <!-- Arms after the legs so that qpos[7:] and qvel[6:] follow robot.json's joint order. -->
      <body name="left_shoulder_pitch_link" pos="0.019 0.176 0.304">
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.0005 0.0005 0.0005"/>
        <joint name="left_shoulder_pitch" class="shoulder_pitch"/>
        <body name="left_shoulder_abad_link">
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.0006 0.0006 0.0006"/>
          <joint name="left_shoulder_abad" class="shoulder_abad" axis="1 0 0"/>
          <body name="left_upper_arm">
            <joint name="left_shoulder_yaw" class="shoulder_yaw" axis="0 0 1"/>
            <geom name="left_upper_arm" class="upper_arm"/>
            <body name="left_forearm" pos="0 0 -0.26">
              <joint name="left_elbow" class="elbow"/>
              <geom name="left_forearm" class="forearm"/>
              <site name="left_hand" pos="0 0 -0.27" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
      <body name="right_shoulder_pitch_link" pos="0.019 -0.176 0.304">
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.0005 0.0005 0.0005"/>
        <joint name="right_shoulder_pitch" class="shoulder_pitch"/>
        <body name="right_shoulder_abad_link">
          <inertial pos="0 0 0" mass="0.6" diaginertia="0.0006 0.0006 0.0006"/>
          <joint name="right_shoulder_abad" class="shoulder_abad" axis="-1 0 0"/>
          <body name="right_upper_arm">
            <joint name="right_shoulder_yaw" class="shoulder_yaw" axis="0 0 -1"/>
            <geom name="right_upper_arm" class="upper_arm"/>
            <body name="right_forearm" pos="0 0 -0.26">
              <joint name="right_elbow" class="elbow"/>
              <geom name="right_forearm" class="forearm"/>
              <site name="right_hand" pos="0 0 -0.27" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- Self-collision pairs for the n_c penalty (DFM Table III): the legs against each other and the forearms
      against the torso. condim 1: they only need to push apart. -->
    <pair name="selfcol_thighs" geom1="left_thigh" geom2="right_thigh" condim="1"/>
    <pair name="selfcol_shanks" geom1="left_shank" geom2="right_shank" condim="1"/>
    <pair name="selfcol_feet" geom1="left_foot" geom2="right_foot" condim="1"/>
    <pair name="selfcol_left_forearm_trunk" geom1="left_forearm" geom2="trunk" condim="1"/>
    <pair name="selfcol_right_forearm_trunk" geom1="right_forearm" geom2="trunk" condim="1"/>
  </contact>

  <actuator>
    <!-- Position servos named like their joints, in robot.json order; ctrlrange = joint range. -->
    <position name="left_hip_yaw" joint="left_hip_yaw" class="hip_yaw"/>
    <position name="left_hip_abad" joint="left_hip_abad" class="hip_abad"/>
    <position name="left_hip_pitch" joint="left_hip_pitch" class="hip_pitch"/>
    <position name="left_knee" joint="left_knee" class="knee"/>
    <position name="left_ankle" joint="left_ankle" class="ankle"/>
    <position name="right_hip_yaw" joint="right_hip_yaw" class="hip_yaw"/>
    <position name="right_hip_abad" joint="right_hip_abad" class="hip_abad"/>
    <position name="right_hip_pitch" joint="right_hip_pitch" class="hip_pitch"/>
    <position name="right_knee" joint="right_knee" class="knee"/>
    <position name="right_ankle" joint="right_ankle" class="ankle"/>
    <position name="left_shoulder_pitch" joint="left_shoulder_pitch" class="shoulder_pitch"/>
    <position name="left_shoulder_abad" joint="left_shoulder_abad" class="shoulder_abad"/>
    <position name="left_shoulder_yaw" joint="left_shoulder_yaw" class="shoulder_yaw"/>
    <position name="left_elbow" joint="left_elbow" class="elbow"/>
    <position name="right_shoulder_pitch" joint="right_shoulder_pitch" class="shoulder_pitch"/>
    <position name="right_shoulder_abad" joint="right_shoulder_abad" class="shoulder_abad"/>
    <position name="right_shoulder_yaw" joint="right_shoulder_yaw" class="shoulder_yaw"/>
    <position name="right_elbow" joint="right_elbow" class="elbow"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <velocimeter name="imu_vel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <framezaxis name="imu_zaxis" objtype="site" objname="imu"/>
    <framelinvel name="left_foot_vel" objtype="geom" objname="left_foot"/>
    <framelinvel name="right_foot_vel" objtype="geom" objname="right_foot"/>
    <!-- One sensor per self-collision pair, named like the pair; n_c (DFM Table III) is their sum. -->
    <contact name="selfcol_thighs" geom1="left_thigh" geom2="right_thigh" data="found" num="1"/>
    <contact name="selfcol_shanks" geom1="left_shank" geom2="right_shank" data="found" num="1"/>
    <contact name="selfcol_feet" geom1="left_foot" geom2="right_foot" data="found" num="1"/>
    <contact name="selfcol_left_forearm_trunk" geom1="left_forearm" geom2="trunk" data="found" num="1"/>
    <contact name="selfcol_right_forearm_trunk" geom1="right_forearm" geom2="trunk" data="found" num="1"/>
  </sensor>
</mujoco>
