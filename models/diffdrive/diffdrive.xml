<!--
  Two-wheeled differential-drive robot of Cosic et al. 2013 (formation-mj).

  Robot only: no floor, no light (see scene.xml). Where every value comes from
  is recorded in README.md. Units: m, kg, s, rad.

  Kinematic values from the paper: wheel radius r = 0.06, half track b = 0.15.
  Planar root: slide x, slide y, slide z (so gravity loads the wheels), hinge
  yaw. There is no pitch/roll freedom and hence no caster.

  Contact bits (contype / conaffinity), see README.md:
    bit 0 (1) ground : floor contype=1 conaffinity=0; wheels contype=0 conaffinity=1
    bit 1 (2) bumper : bumper contype=2 conaffinity=2; obstacles contype=0 conaffinity=2
  So wheels touch only the floor, bumpers touch bumpers and obstacles, and
  nothing else (visual geoms are 0/0) generates contacts.
-->
<mujoco model="diffdrive">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002" integrator="implicitfast" cone="elliptic"/>

  <default>
    <default class="diffdrive">
      <default class="wheel">
        <!-- armature: geared-motor rotor inertia seen at the wheel; with the wheel's own
             1.8e-4 it makes kv * timestep / I = 0.98 <= 1, so a saturated wheel that
             slips or lifts off does not chatter (see README.md) -->
        <joint type="hinge" axis="0 1 0" damping="0.002" armature="0.01"/>
        <velocity kv="5" forcerange="-1.2 1.2" ctrlrange="-27 27" ctrllimited="true"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" condim="3"/>
        <default class="wheel_collision">
          <!-- Sphere of the wheel radius: exact rolling radius, cheapest plane contact.
               Its lateral overhang touches nothing but the floor (contact bits).
               priority 1: the wheel's friction and solref win over the floor's. -->
          <geom type="sphere" size="0.06" contype="0" conaffinity="1" priority="1"
                friction="2 0.005 0.0001" solref="0.01 1" rgba="0.8 0.2 0.2 0.4"/>
        </default>
        <default class="bumper">
          <!-- radius 0.18 > b + wheel half-width = 0.1625; z span 0.05..0.15 m above
               the floor when the base sits at z = r = 0.06 -->
          <geom type="cylinder" size="0.18 0.05" pos="0 0 0.04" contype="2" conaffinity="2"
                friction="0.3 0.005 0.0001" rgba="0.2 0.6 0.9 0.3"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="chassis" rgba="0.25 0.45 0.75 1"/>
    <material name="tyre" rgba="0.1 0.1 0.1 1"/>
    <material name="marker" rgba="0.95 0.8 0.1 1"/>
  </asset>

  <worldbody>
    <!-- Base origin at wheel-centre height r = 0.06 m: wheels just touch z = 0. -->
    <body name="base" pos="0 0 0.06" childclass="diffdrive">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <!-- Chassis 2 kg, inertia of a uniform cylinder r = 0.18 m, h = 0.10 m. -->
      <inertial pos="0 0 0.04" mass="2" diaginertia="0.01787 0.01787 0.0324"/>
      <geom name="chassis" class="visual" type="cylinder" size="0.17 0.04" pos="0 0 0.05"
            material="chassis"/>
      <geom name="heading" class="visual" type="box" size="0.05 0.015 0.005" pos="0.11 0 0.095"
            material="marker"/>
      <geom name="bumper" class="bumper"/>
      <!-- Sensor sites (README.md "Sensors"): imu at the chassis centre on the yaw axis with
           the base's axes, so the gyro's z is the yaw rate; lidar on the yaw axis 0.135 m above
           the floor, between the wheel tops (0.12 m) and the bumper top (0.15 m), so a
           horizontal scan from it crosses every bumper and obstacle and no wheel. -->
      <site name="imu" pos="0 0 0.04" size="0.01" group="4"/>
      <site name="lidar" pos="0 0 0.075" size="0.01" group="4"/>
      <body name="left_wheel" pos="0 0.15 0">
        <!-- Disk 0.1 kg, width w = 0.025: I_axis = m r^2 / 2, I_diam = m (3 r^2 + w^2) / 12. -->
        <inertial pos="0 0 0" mass="0.1" diaginertia="9.5e-5 1.8e-4 9.5e-5"/>
        <joint name="left_wheel" class="wheel"/>
        <geom name="left_wheel" class="wheel_collision"/>
        <geom name="left_tyre" class="visual" type="cylinder" size="0.06 0.0125" zaxis="0 1 0"
              material="tyre"/>
      </body>
      <body name="right_wheel" pos="0 -0.15 0">
        <inertial pos="0 0 0" mass="0.1" diaginertia="9.5e-5 1.8e-4 9.5e-5"/>
        <joint name="right_wheel" class="wheel"/>
        <geom name="right_wheel" class="wheel_collision"/>
        <geom name="right_tyre" class="visual" type="cylinder" size="0.06 0.0125" zaxis="0 1 0"
              material="tyre"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Positive command = forward rolling (+x of the base) on both wheels. -->
    <velocity name="left" class="wheel" joint="left_wheel"/>
    <velocity name="right" class="wheel" joint="right_wheel"/>
  </actuator>

  <sensor>
    <!-- Wheel encoders: the hinge angles [rad], unquantised (formation_mj.sensing quantises
         them to the scenario's ticks_per_rev). -->
    <jointpos name="left_encoder" joint="left_wheel"/>
    <jointpos name="right_encoder" joint="right_wheel"/>
    <!-- Rate gyro [rad/s] in the imu site's frame; z is the yaw rate. -->
    <gyro name="gyro" site="imu"/>
  </sensor>
</mujoco>
