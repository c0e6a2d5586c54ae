<!-- Shared by every arena: rendering settings, materials, the room (floor, four walls, ceiling) and
     lights. Walls are mocap bodies so that each reset moves them to the sampled room size without
     recompiling the model; they are longer than any room so corners stay closed.
     Rendering is tuned for a CPU rasteriser: no shadows, no multisampling, no reflections. -->
<mujoco>
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.02" integrator="implicitfast"/>
  <statistic extent="10" center="0 0 1"/>
  <visual>
    <global offwidth="640" offheight="480" fovy="45"/>
    <quality shadowsize="0" offsamples="0" numslices="16" numstacks="8"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="0.005" zfar="12"/>
  </visual>
  <asset>
    <material name="floor" rgba="0.62 0.61 0.60 1" specular="0" shininess="0"/>
    <material name="wall" rgba="0.80 0.80 0.82 1" specular="0" shininess="0"/>
    <material name="ceiling" rgba="0.60 0.60 0.60 1" specular="0"/>
    <material name="gold" rgba="0.85 0.64 0.10 1" specular="0.6" shininess="0.6"/>
    <material name="white" rgba="0.93 0.93 0.93 1" specular="0.1"/>
    <material name="pole" rgba="0.55 0.55 0.58 1" specular="0.2"/>
    <material name="disk" rgba="0.02 0.02 0.02 1" specular="0" shininess="0"/>
  </asset>
  <default>
    <!-- contype/conaffinity: the robot (1/1) collides with the floor and with walls and pedestals
         (2/1); the static pieces never test each other. Decorations are visual only (0/0). -->
    <default class="static">
      <geom contype="2" conaffinity="1" friction="0.6 0.005 0.0001"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0"/>
    </default>
  </default>
  <!-- Light comes from the headlight alone, and planes use a coarse render grid (size[2] = 10 m):
       each extra light or quad costs llvmpipe frame rate. Walls are lighter than the floor so
       their foot stays visible without a skirting texture. -->
  <worldbody>
    <geom name="floor" type="plane" size="30 30 10" material="floor" contype="2" conaffinity="1" friction="1.0 0.005 0.0001"/>
    <geom name="ceiling" type="plane" size="30 30 10" pos="0 0 3" euler="180 0 0" material="ceiling" class="visual" group="2"/>
    <body name="wall_east" mocap="true" pos="10 0 1.5" euler="0 0 90">
      <geom name="wall_east" type="box" size="21 0.1 1.5" material="wall" class="static"/>
    </body>
    <body name="wall_west" mocap="true" pos="-10 0 1.5" euler="0 0 90">
      <geom name="wall_west" type="box" size="21 0.1 1.5" material="wall" class="static"/>
    </body>
    <body name="wall_north" mocap="true" pos="0 10 1.5">
      <geom name="wall_north" type="box" size="21 0.1 1.5" material="wall" class="static"/>
    </body>
    <body name="wall_south" mocap="true" pos="0 -10 1.5">
      <geom name="wall_south" type="box" size="21 0.1 1.5" material="wall" class="static"/>
    </body>
  </worldbody>
</mujoco>
