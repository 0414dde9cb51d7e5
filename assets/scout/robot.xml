<!--
  AgileX Scout 2.0, skid-steer.
  Frame: base_link at the centre of the chassis box, REP-103 (x forward, y left, z up).
  Overall 0.93 x 0.70 x 0.35 m; wheelbase 0.498 m; track 0.582 m; wheel radius 0.165 m;
  ground clearance 0.135 m. Mass 62 kg (chassis 48.9 kg, 4 x 3 kg wheels, 1.1 kg of LiDAR and mast); MuJoCo computes the
  inertia of each body from its geoms' shapes and masses (no hand-written inertia).
-->
<mujoco model="scout">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="scout">
      <geom group="1" contype="3" conaffinity="3" condim="3" friction="0.9 0.01 0.001"
            solref="0.01 1" solimp="0.95 0.99 0.001"/>
      <site group="1" size="0.02" rgba="1 0.5 0 1"/>
      <default class="chassis">
        <geom type="box" rgba="0.85 0.85 0.8 1"/>
      </default>
      <default class="wheel">
        <!-- Armature: rotor inertia reflected through the 1:30 gearbox. -->
        <joint type="hinge" axis="0 1 0" damping="0.05" armature="0.1" frictionloss="0.1"/>
        <!-- Tyre-ground contact: a sphere rolls smoothly on planes and heightfields (one contact,
             no edge chatter) and touches only the ground (contype/conaffinity bit 2). -->
        <geom type="sphere" size="0.165" mass="3.0" contype="2" conaffinity="2" rgba="0.12 0.12 0.12 1"/>
        <default class="tyre_side">
          <!-- The tyre's true 0.118 m width for collisions with trunks, posts and obstacles (bit 1). -->
          <geom type="cylinder" size="0.165 0.059" zaxis="0 1 0" mass="0" contype="1" conaffinity="1"/>
        </default>
      </default>
      <default class="suspension">
        <!-- Independent spring-damper per wheel: 4400 N/m (about 3 Hz with the 12.5 kg sprung mass
             per corner), damping ratio 0.5; springref preloads it so the static ride height is
             the design height. Without it, skid-steer scrubbing makes rigid wheels chatter. -->
        <joint type="slide" axis="0 0 1" range="-0.04 0.04" stiffness="4400" springref="-0.028"
               damping="235" armature="0.5"/>
      </default>
      <default class="wheel_motor">
        <!-- Velocity servo per wheel: kv in N*m/(rad/s); torque limit of the geared hub motor. -->
        <velocity kv="100" forcerange="-60 60" ctrlrange="-12 12"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" pos="0 0 0.2425" childclass="scout">
      <freejoint name="root"/>
      <!-- Chassis: 0.93 long, 0.44 wide (between the wheels), 0.215 high (0.135..0.35 m above ground). -->
      <geom name="chassis" class="chassis" size="0.465 0.22 0.1075" mass="48.9"/>
      <site name="imu" pos="0 0 0"/>
      <site name="lidar" pos="0.20 0 0.25"/>
      <site name="gnss_antenna" pos="-0.30 0 0.45"/>
      <site name="front_camera" pos="0.47 0 0.05"/>
      <!-- MuJoCo cameras look along -z with +y up: xyaxes maps camera x to -y_body, y to z_body. -->
      <camera name="front_camera" pos="0.47 0 0.05" xyaxes="0 -1 0 0 0 1" fovy="60"/>
      <!-- Side cameras on the deck, 0.54 m above the ground, looking square across the alley at
           the tags on the row beside the robot (the tags face the alley: a forward camera sees
           them edge-on). -->
      <site name="left_camera" pos="0 0.20 0.30"/>
      <camera name="left_camera" pos="0 0.20 0.30" xyaxes="1 0 0 0 0 1" fovy="60"/>
      <site name="right_camera" pos="0 -0.20 0.30"/>
      <camera name="right_camera" pos="0 -0.20 0.30" xyaxes="-1 0 0 0 0 1" fovy="60"/>
      <geom name="lidar_housing" type="cylinder" size="0.05 0.04" pos="0.20 0 0.19" mass="0.8"
            rgba="0.1 0.1 0.1 1" contype="0" conaffinity="0"/>
      <geom name="gnss_mast" type="cylinder" size="0.012 0.175" pos="-0.30 0 0.275" mass="0.3"
            rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>

      <body name="wheel_front_left" pos="0.249 0.291 -0.0775">
        <joint name="suspension_front_left" class="suspension"/>
        <joint name="wheel_front_left" class="wheel"/>
        <geom name="wheel_front_left" class="wheel"/>
        <geom name="tyre_side_front_left" class="tyre_side"/>
      </body>
      <body name="wheel_front_right" pos="0.249 -0.291 -0.0775">
        <joint name="suspension_front_right" class="suspension"/>
        <joint name="wheel_front_right" class="wheel"/>
        <geom name="wheel_front_right" class="wheel"/>
        <geom name="tyre_side_front_right" class="tyre_side"/>
      </body>
      <body name="wheel_rear_left" pos="-0.249 0.291 -0.0775">
        <joint name="suspension_rear_left" class="suspension"/>
        <joint name="wheel_rear_left" class="wheel"/>
        <geom name="wheel_rear_left" class="wheel"/>
        <geom name="tyre_side_rear_left" class="tyre_side"/>
      </body>
      <body name="wheel_rear_right" pos="-0.249 -0.291 -0.0775">
        <joint name="suspension_rear_right" class="suspension"/>
        <joint name="wheel_rear_right" class="wheel"/>
        <geom name="wheel_rear_right" class="wheel"/>
        <geom name="tyre_side_rear_right" class="tyre_side"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="wheel_front_left" joint="wheel_front_left" class="wheel_motor"/>
    <velocity name="wheel_front_right" joint="wheel_front_right" class="wheel_motor"/>
    <velocity name="wheel_rear_left" joint="wheel_rear_left" class="wheel_motor"/>
    <velocity name="wheel_rear_right" joint="wheel_rear_right" class="wheel_motor"/>
  </actuator>

  <sensor>
    <framequat name="base_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <jointvel name="wheel_front_left_vel" joint="wheel_front_left"/>
    <jointvel name="wheel_front_right_vel" joint="wheel_front_right"/>
    <jointvel name="wheel_rear_left_vel" joint="wheel_rear_left"/>
    <jointvel name="wheel_rear_right_vel" joint="wheel_rear_right"/>
  </sensor>
</mujoco>
