<!-- MIT Humanoid on a flat floor: the file an env loads (robot.json "scene"). Floor contacts are explicit pairs, so
  MJX checks only foot-floor (2) and the fall pairs (8), besides the self-collision pairs in mit_humanoid.xml. -->
<mujoco model="mit_humanoid scene">
  <include file="mit_humanoid.xml"/>

  <statistic center="0 0 0.6" extent="1.5"/>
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
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
  </worldbody>

  <contact>
    <!-- Feet: rubber soles on the floor, friction 1.0 (estimate), condim 3. -->
    <pair name="left_foot_floor" geom1="left_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="right_foot_floor" geom1="right_foot" geom2="floor" condim="3" friction="1 1"/>
    <!-- Falls: anything but a foot on the floor; these also hold a fallen robot above the floor. -->
    <pair name="fall_trunk" geom1="trunk" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_head" geom1="head" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_left_upper_arm" geom1="left_upper_arm" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_right_upper_arm" geom1="right_upper_arm" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_left_forearm" geom1="left_forearm" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_right_forearm" geom1="right_forearm" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_left_shank" geom1="left_shank" geom2="floor" condim="3" friction="0.8 0.8"/>
    <pair name="fall_right_shank" geom1="right_shank" geom2="floor" condim="3" friction="0.8 0.8"/>
  </contact>

  <sensor>
    <!-- Foot switches: 1 while the foot touches the floor (a horizontal capsule on a plane makes up to 2). -->
    <contact name="left_foot_contact" geom1="left_foot" geom2="floor" data="found" num="1"/>
    <contact name="right_foot_contact" geom1="right_foot" geom2="floor" data="found" num="1"/>
    <!-- Fall detection, named like their pairs: nonzero while that geom touches the floor. -->
    <contact name="fall_trunk" geom1="trunk" geom2="floor" data="found" num="1"/>
    <contact name="fall_head" geom1="head" geom2="floor" data="found" num="1"/>
    <contact name="fall_left_upper_arm" geom1="left_upper_arm" geom2="floor" data="found" num="1"/>
    <contact name="fall_right_upper_arm" geom1="right_upper_arm" geom2="floor" data="found" num="1"/>
    <contact name="fall_left_forearm" geom1="left_forearm" geom2="floor" data="found" num="1"/>
    <contact name="fall_right_forearm" geom1="right_forearm" geom2="floor" data="found" num="1"/>
    <contact name="fall_left_shank" geom1="left_shank" geom2="floor" data="found" num="1"/>
    <contact name="fall_right_shank" geom1="right_shank" geom2="floor" data="found" num="1"/>
  </sensor>

  <keyframe>
    <!-- Standing: knees bent, feet flat, arms hanging with elbows a little bent; targets = the pose. -->
    <key name="home"
      qpos="0 0 0.659 1 0 0 0  0 0 0.52 0.9 0.38  0 0 0.52 0.9 0.38  0 0.1 0 0.4  0 0.1 0 0.4"
      ctrl="0 0 0.52 0.9 0.38  0 0 0.52 0.9 0.38  0 0.1 0 0.4  0 0.1 0 0.4"/>
  </keyframe>
</mujoco>
