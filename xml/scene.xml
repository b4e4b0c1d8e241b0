<!-- One model for every task (flat, over, down, up, walk): the obstacle is a mocap box whose
     pose and size locust_mjx.scene sets per episode (mocap_pos, geom_size), so a batch of MJX
     environments can hold different tasks with one compiled model. The box is compiled at its
     largest size so that its bounding sphere (used for collision culling) covers every task. -->
<mujoco model="locust_scene">
  <include file="locust.xml"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="1280" offheight="720"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.85 0.88" rgb2="0.72 0.75 0.78"
             width="300" height="300" mark="edge" markrgb="0.6 0.6 0.6"/>
    <material name="grid" texture="grid" texrepeat="10 10" texuniform="true" reflectance="0.05"/>
    <material name="obstacle" rgba="0.55 0.42 0.32 1"/>
    <material name="target" rgba="0.9 0.15 0.15 0.8"/>
  </asset>
  <worldbody>
    <light pos="0.3 -0.6 1.2" dir="-0.2 0.5 -1" directional="true"/>
    <!-- conaffinity 3: the feet and torso (contype 1) and the links (contype 2) -->
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="3"
          friction="0.9 0.01 0.001"/>
    <body name="obstacle" mocap="true" pos="0 0 -1">
      <!-- conaffinity 3, as the floor's -->
      <geom name="obstacle_box" type="box" size="0.5 0.3 0.1" material="obstacle" contype="0"
            conaffinity="3" friction="0.9 0.01 0.001"/>
    </body>
    <body name="target" mocap="true" pos="0.5 0 0">
      <geom name="target_disc" type="cylinder" size="0.02 0.0005" material="target" contype="0"
            conaffinity="0"/>
      <geom name="target_pole" type="capsule" fromto="0 0 0 0 0 0.05" size="0.002"
            material="target" contype="0" conaffinity="0"/>
    </body>
    <camera name="side" pos="0.35 -1.1 0.25" xyaxes="1 0 0 0 0.25 1" fovy="45"/>
  </worldbody>
</mujoco>
