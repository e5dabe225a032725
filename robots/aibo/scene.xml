<!-- aibo on a flat floor: the file the dfm_jax envs load (robot.SCENE_XML). Floor contacts are explicit pairs, so
  MJX checks only paw-floor (4) and the two fall pairs, besides the self-collision pairs in aibo.xml. -->
<mujoco model="aibo scene">
  <include file="aibo.xml"/>

  <statistic center="0 0 0.1" extent="0.5"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" width="300" height="300"
      mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 2" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
  </worldbody>

  <contact>
    <!-- Paws: rubber on floor, friction 1.0 (estimate), condim 3. -->
    <pair name="FL_foot_floor" geom1="FL_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="FR_foot_floor" geom1="FR_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="RL_foot_floor" geom1="RL_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="RR_foot_floor" geom1="RR_foot" geom2="floor" condim="3" friction="1 1"/>
    <!-- Falls: trunk or head touching the floor; they also keep a fallen robot above the floor. -->
    <pair name="fall_trunk" geom1="trunk" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_head" geom1="head" geom2="floor" condim="3" friction="0.8 0.8"/>
  </contact>

  <sensor>
    <!-- Binary paw switches (DFM: f_c from binary contact sensors): 1 while the paw touches the floor. -->
    <contact name="FL_foot_contact" geom1="FL_foot" geom2="floor" data="found" num="1"/>
    <contact name="FR_foot_contact" geom1="FR_foot" geom2="floor" data="found" num="1"/>
    <contact name="RL_foot_contact" geom1="RL_foot" geom2="floor" data="found" num="1"/>
    <contact name="RR_foot_contact" geom1="RR_foot" geom2="floor" data="found" num="1"/>
    <!-- Fall detection, named like their pairs: nonzero while trunk or head touches the floor. -->
    <contact name="fall_trunk" geom1="trunk" geom2="floor" data="found" num="1"/>
    <contact name="fall_head" geom1="head" geom2="floor" data="found" num="1"/>
  </sensor>

  <keyframe>
    <!-- Standing: trunk at its settled height under PD, joints at robot.HOME_QPOS, targets = HOME_QPOS. -->
    <key name="home"
      qpos="0 0 0.130 1 0 0 0  -0.5 0 1  -0.5 0 1  0.5 0 1  0.5 0 1  0 0"
      ctrl="-0.5 0 1  -0.5 0 1  0.5 0 1  0.5 0 1  0 0"/>
  </keyframe>
</mujoco>
