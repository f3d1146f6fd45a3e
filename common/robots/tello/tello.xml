<!--
  Tello: 15.8 kg biped, free-floating torso + 5 joints per leg (hip yaw, hip roll, hip pitch,
  knee, ankle), 10 motors acting through a linearised differential transmission.
  Every number is sourced in README.md next to this file. Conventions (docs/robot.md):
  x forward, y left, z up; both legs use the same joint axes (yaw +z, roll +x, pitch/knee/ankle
  +y), so knee flexion is positive and hip flexion (leg forward) is negative.
  Motors are actuators on fixed tendons: tendon m has coefficients row m of J_MJ^-1, so its
  length rate is the motor output speed and its force maps to joint torques by J_MJ^-T.
-->
<mujoco model="tello">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="tello">
      <!-- stiff joint limits (time constant 2 dt): the default 0.02 s lets a full-torque
           motor overshoot a limit by 0.3 rad -->
      <joint damping="0.05" frictionloss="0.01" solreflimit="0.002 1"/>
      <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.25 0.27 0.3 1"/>
      <site group="4" size="0.006" rgba="1 0.3 0.1 1"/>
      <default class="yaw">
        <!-- reflected rotor inertia: 6^2 * 5.1512e-5 kg m^2, one motor -->
        <joint axis="0 0 1" range="-0.436 0.436" armature="1.8544e-3"/>
      </default>
      <default class="roll">
        <!-- 2 * (1/0.93)^2 * 1.8544e-3: both hip motors reflect through the roll lever -->
        <joint axis="1 0 0" range="-0.649 0.649" armature="4.2884e-3"/>
      </default>
      <default class="pitch">
        <!-- 2 * 1.8544e-3: the two hip motors through the pitch differential -->
        <joint axis="0 1 0" range="-1.571 0.401" armature="3.7088e-3"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="0.285 2.031" armature="3.7088e-3"/>
      </default>
      <default class="ankle">
        <joint axis="0 1 0" range="-0.646 0.262" armature="3.7088e-3"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="collision">
        <!-- collide with the floor only (floor contype 1); never with each other (contype 0) -->
        <geom contype="0" conaffinity="1" group="3" rgba="0.8 0.2 0.2 0.3"/>
        <default class="foot_contact">
          <geom type="sphere" size="0.008" friction="1.0 0.005 0.0001" condim="3"
                solref="0.008 1" rgba="0.1 0.6 0.9 1"/>
        </default>
      </default>
      <default class="rotor">
        <geom type="cylinder" size="0.035 0.015" rgba="0.6 0.6 0.62 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="torso" pos="0 0 0.70" childclass="tello">
      <freejoint name="root"/>
      <!-- torso takes the rest of 15.8 kg: 15.8 - 2 x (3.72 links + 0.35 rotors) = 7.66 -->
      <inertial pos="0.0073 0 -0.0023" mass="7.66" diaginertia="0.1276 0.0529 0.0974"/>
      <geom class="visual" type="box" pos="0 0 0.06" size="0.07 0.13 0.09" rgba="0.2 0.22 0.25 1"/>
      <geom class="visual" type="box" pos="0.072 0 0.09" size="0.004 0.06 0.03" rgba="0.9 0.5 0.1 1"/>
      <geom class="collision" type="box" pos="0 0 0.06" size="0.07 0.13 0.09"/>
      <site name="imu" pos="0 0 0"/>

      <!-- the hip-yaw motors sit on the torso, above each hip clamp -->
      <body name="left_hip_yaw_rotor" pos="0 0.126 -0.026">
        <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
        <geom class="rotor"/>
      </body>
      <body name="right_hip_yaw_rotor" pos="0 -0.126 -0.026">
        <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
        <geom class="rotor"/>
      </body>

      <!-- ================================ left leg ================================ -->
      <body name="left_hip_clamp" pos="0 0.126 -0.087">
        <joint name="left_hip_yaw" class="yaw"/>
        <inertial pos="-0.001 0 -0.0069" mass="1.33" diaginertia="0.0032 0.0033 0.0027"/>
        <geom class="visual" type="box" pos="0 0 -0.05" size="0.045 0.03 0.06"/>
        <geom class="collision" type="box" pos="0 0 -0.05" size="0.045 0.03 0.06"/>
        <!-- the two hip (roll/pitch differential) motors ride on the clamp -->
        <body name="left_hip_rotor_1" pos="0 0.04 -0.07" quat="0.7071068 0.7071068 0 0">
          <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
          <geom class="rotor"/>
        </body>
        <body name="left_hip_rotor_2" pos="0 -0.04 -0.07" quat="0.7071068 0.7071068 0 0">
          <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
          <geom class="rotor"/>
        </body>
        <body name="left_gimbal" pos="0 0 -0.1425">
          <joint name="left_hip_roll" class="roll"/>
          <inertial pos="-0.0027 0 0.0258" mass="0.44" diaginertia="0.0018 0.0017 0.0015"/>
          <geom class="visual" type="cylinder" size="0.03 0.04" quat="0.7071068 0 0.7071068 0"/>
          <body name="left_thigh" pos="0 0 0">
            <joint name="left_hip_pitch" class="pitch"/>
            <inertial pos="0.003 0 -0.0323" mass="1.54" diaginertia="0.0103 0.0097 0.0027"/>
            <geom class="visual" type="cylinder" size="0.035 0.045" quat="0.7071068 0.7071068 0 0"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.2286" size="0.028"/>
            <geom class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.2286" size="0.028"/>
            <!-- the knee/ankle differential motors sit at the top of the thigh -->
            <body name="left_knee_ankle_rotor_1" pos="0 0.02655 -0.03" quat="0.7071068 0.7071068 0 0">
              <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
              <geom class="rotor" size="0.03 0.012"/>
            </body>
            <body name="left_knee_ankle_rotor_2" pos="0 -0.02655 -0.03" quat="0.7071068 0.7071068 0 0">
              <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
              <geom class="rotor" size="0.03 0.012"/>
            </body>
            <body name="left_shin" pos="0 0 -0.2286">
              <joint name="left_knee" class="knee"/>
              <inertial pos="0.0047 0 -0.1043" mass="0.31" diaginertia="0.0054 0.0054 0.0001"/>
              <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.26" size="0.018" rgba="0.35 0.37 0.4 1"/>
              <geom class="collision" type="capsule" fromto="0 0 0 0 0 -0.22" size="0.018"/>
              <body name="left_foot" pos="0 0 -0.26">
                <joint name="left_ankle" class="ankle"/>
                <inertial pos="0.0042 0 -0.0251" mass="0.10" diaginertia="0.94e-4 1.773e-4 0.901e-4"/>
                <geom class="visual" type="box" pos="0.025 0 -0.029" size="0.082 0.018 0.006" rgba="0.1 0.6 0.9 1"/>
                <geom class="visual" type="capsule" fromto="0 0 0 0.01 0 -0.025" size="0.012"/>
                <!-- line foot: toe and heel spheres whose lowest points are the contact points -->
                <geom name="left_toe" class="foot_contact" pos="0.10 0 -0.033"/>
                <geom name="left_heel" class="foot_contact" pos="-0.05 0 -0.033"/>
                <site name="left_toe" pos="0.10 0 -0.041"/>
                <site name="left_heel" pos="-0.05 0 -0.041"/>
                <site name="left_foot" pos="0.025 0 -0.041"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ================================ right leg =============================== -->
      <body name="right_hip_clamp" pos="0 -0.126 -0.087">
        <joint name="right_hip_yaw" class="yaw"/>
        <inertial pos="-0.001 0 -0.0069" mass="1.33" diaginertia="0.0032 0.0033 0.0027"/>
        <geom class="visual" type="box" pos="0 0 -0.05" size="0.045 0.03 0.06"/>
        <geom class="collision" type="box" pos="0 0 -0.05" size="0.045 0.03 0.06"/>
        <body name="right_hip_rotor_1" pos="0 0.04 -0.07" quat="0.7071068 0.7071068 0 0">
          <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
          <geom class="rotor"/>
        </body>
        <body name="right_hip_rotor_2" pos="0 -0.04 -0.07" quat="0.7071068 0.7071068 0 0">
          <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
          <geom class="rotor"/>
        </body>
        <body name="right_gimbal" pos="0 0 -0.1425">
          <joint name="right_hip_roll" class="roll"/>
          <inertial pos="-0.0027 0 0.0258" mass="0.44" diaginertia="0.0018 0.0017 0.0015"/>
          <geom class="visual" type="cylinder" size="0.03 0.04" quat="0.7071068 0 0.7071068 0"/>
          <body name="right_thigh" pos="0 0 0">
            <joint name="right_hip_pitch" class="pitch"/>
            <inertial pos="0.003 0 -0.0323" mass="1.54" diaginertia="0.0103 0.0097 0.0027"/>
            <geom class="visual" type="cylinder" size="0.035 0.045" quat="0.7071068 0.7071068 0 0"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.2286" size="0.028"/>
            <geom class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.2286" size="0.028"/>
            <body name="right_knee_ankle_rotor_1" pos="0 0.02655 -0.03" quat="0.7071068 0.7071068 0 0">
              <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
              <geom class="rotor" size="0.03 0.012"/>
            </body>
            <body name="right_knee_ankle_rotor_2" pos="0 -0.02655 -0.03" quat="0.7071068 0.7071068 0 0">
              <inertial pos="0 0 0" mass="0.07" diaginertia="2.5984e-5 2.5984e-5 5.1512e-5"/>
              <geom class="rotor" size="0.03 0.012"/>
            </body>
            <body name="right_shin" pos="0 0 -0.2286">
              <joint name="right_knee" class="knee"/>
              <inertial pos="0.0047 0 -0.1043" mass="0.31" diaginertia="0.0054 0.0054 0.0001"/>
              <geom class="visual" type="capsule" fromto="0 0 0 0 0 -0.26" size="0.018" rgba="0.35 0.37 0.4 1"/>
              <geom class="collision" type="capsule" fromto="0 0 0 0 0 -0.22" size="0.018"/>
              <body name="right_foot" pos="0 0 -0.26">
                <joint name="right_ankle" class="ankle"/>
                <inertial pos="0.0042 0 -0.0251" mass="0.10" diaginertia="0.94e-4 1.773e-4 0.901e-4"/>
                <geom class="visual" type="box" pos="0.025 0 -0.029" size="0.082 0.018 0.006" rgba="0.1 0.6 0.9 1"/>
                <geom class="visual" type="capsule" fromto="0 0 0 0.01 0 -0.025" size="0.012"/>
                <geom name="right_toe" class="foot_contact" pos="0.10 0 -0.033"/>
                <geom name="right_heel" class="foot_contact" pos="-0.05 0 -0.033"/>
                <site name="right_toe" pos="0.10 0 -0.041"/>
                <site name="right_heel" pos="-0.05 0 -0.041"/>
                <site name="right_foot" pos="0.025 0 -0.041"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!--
    Motor tendons, per leg (J_MJ^-1 rows; 1/(2 x 0.465) = 1.0752688172):
      m1 = yaw;  m2 = pitch + roll/0.93;  m3 = pitch - roll/0.93;  m4 = knee + ankle;  m5 = knee - ankle
  -->
  <tendon>
    <fixed name="left_m1"><joint joint="left_hip_yaw" coef="1"/></fixed>
    <fixed name="left_m2"><joint joint="left_hip_roll" coef="1.0752688172"/><joint joint="left_hip_pitch" coef="1"/></fixed>
    <fixed name="left_m3"><joint joint="left_hip_roll" coef="-1.0752688172"/><joint joint="left_hip_pitch" coef="1"/></fixed>
    <fixed name="left_m4"><joint joint="left_knee" coef="1"/><joint joint="left_ankle" coef="1"/></fixed>
    <fixed name="left_m5"><joint joint="left_knee" coef="1"/><joint joint="left_ankle" coef="-1"/></fixed>
    <fixed name="right_m1"><joint joint="right_hip_yaw" coef="1"/></fixed>
    <fixed name="right_m2"><joint joint="right_hip_roll" coef="1.0752688172"/><joint joint="right_hip_pitch" coef="1"/></fixed>
    <fixed name="right_m3"><joint joint="right_hip_roll" coef="-1.0752688172"/><joint joint="right_hip_pitch" coef="1"/></fixed>
    <fixed name="right_m4"><joint joint="right_knee" coef="1"/><joint joint="right_ankle" coef="1"/></fixed>
    <fixed name="right_m5"><joint joint="right_knee" coef="1"/><joint joint="right_ankle" coef="-1"/></fixed>
  </tendon>

  <!-- torques at the motor output (after the 6:1 gearbox); the sim's motor model applies the
       torque-speed line, ctrlrange is the 17.2 N m peak as a last guard -->
  <actuator>
    <motor name="left_m1" tendon="left_m1" ctrlrange="-17.2 17.2"/>
    <motor name="left_m2" tendon="left_m2" ctrlrange="-17.2 17.2"/>
    <motor name="left_m3" tendon="left_m3" ctrlrange="-17.2 17.2"/>
    <motor name="left_m4" tendon="left_m4" ctrlrange="-17.2 17.2"/>
    <motor name="left_m5" tendon="left_m5" ctrlrange="-17.2 17.2"/>
    <motor name="right_m1" tendon="right_m1" ctrlrange="-17.2 17.2"/>
    <motor name="right_m2" tendon="right_m2" ctrlrange="-17.2 17.2"/>
    <motor name="right_m3" tendon="right_m3" ctrlrange="-17.2 17.2"/>
    <motor name="right_m4" tendon="right_m4" ctrlrange="-17.2 17.2"/>
    <motor name="right_m5" tendon="right_m5" ctrlrange="-17.2 17.2"/>
  </actuator>

  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
  </sensor>
  <!-- stand: torso upright, CoM 0.580 m above the soles and over the foot centres (midpoint
       toe-heel), feet flat under the hips; solved as docs/robot.md section 5 says -->
  <keyframe>
    <key name="stand"
         qpos="0 0 0.694756 1 0 0 0
               0 0 -0.519346 1.038062 -0.518717
               0 0 -0.519346 1.038062 -0.518717"/>
  </keyframe>
</mujoco>
