<!--
  World for the diffdrive robot: floor, light, obstacle class.

  formation_mj.scene.build_scene loads this file, removes the included robot
  and attaches one prefixed copy of diffdrive.xml per robot, and adds one static
  body per obstacle using the `obstacle` default class below.
-->
<mujoco model="diffdrive scene">
  <include file="diffdrive.xml"/>

  <statistic center="0 0 0.1" extent="3"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-30"/>
  </visual>

  <default>
    <default class="floor">
      <!-- contact bit 0 (ground): only wheels (conaffinity 1) touch the floor -->
      <geom type="plane" contype="1" conaffinity="0" condim="3" friction="1 0.005 0.0001"/>
    </default>
    <default class="obstacle">
      <!-- contact bit 1 (bumper): obstacles touch bumpers only; static, so
           obstacle-obstacle and obstacle-floor are never tested anyway -->
      <geom type="cylinder" contype="0" conaffinity="2" condim="3" friction="0.3 0.005 0.0001"
            rgba="0.55 0.35 0.25 1"/>
    </default>
  </default>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512"
             height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
              reflectance="0.2"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" class="floor" size="0 0 0.05" material="groundplane"/>
  </worldbody>
</mujoco>
