<!--
  PUMA 560 (Unimation), MJCF model for puma-gym.

  Kinematics: modified Denavit-Hartenberg (Craig) frames of Armstrong, Khatib & Burdick (1986),
  as used by the thesis (puma_gym.robot.params MDH_*). Body "linkI" IS the MDH frame I:
    pos  = (a_{i-1}, -sin(alpha_{i-1}) d_i, cos(alpha_{i-1}) d_i),  quat = Rx(alpha_{i-1}),
    hinge jI about the body z axis at the body origin, so qpos equals the thesis joint angles
    exactly (no offsets, no ranges).
  World frame = thesis base frame 0 (origin at the shoulder, intersection of axes 1 and 2, z up);
  the pedestal goes down to the floor at z = -0.66 (see scene.xml).
  Inertia: Armstrong 1986 link data (params LINK_MASS, LINK_COM, LINK_INERTIA_DIAG) in each
  link's own frame; motor inertias reflected to the joints (params MOTOR_INERTIA) as armature.
  Friction and payload are NOT in this file: puma_gym.plant.mujoco_plant applies them exactly
  (qfrc_applied, xfrc_applied on body "payload").
  Every number and decision is documented in README.md next to this file; tests/plant checks
  that the numbers equal puma_gym.robot.params.
-->
<mujoco model="puma560">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!-- RK4 at 1 ms: explicit 4th-order, near-exact energy conservation for this smooth,
       undamped, contact-free model; same scheme as the analytic plant (README: integrator). -->
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <!-- no contacts anywhere (geoms are for rendering and distance queries only);
         no auto-reset: the plant detects divergence and keeps the last finite state. -->
    <flag contact="disable" autoreset="disable"/>
  </option>

  <default>
    <default class="puma560">
      <joint type="hinge" axis="0 0 1" damping="0" frictionloss="0" armature="0"/>
      <motor gear="1" ctrllimited="true"/>
      <site group="4" rgba="0.9 0.1 0.1 1"/>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" material="puma_cream"/>
        <default class="visual_dark">
          <geom material="puma_dark"/>
        </default>
        <default class="visual_metal">
          <geom material="puma_metal"/>
        </default>
      </default>
      <default class="collision">
        <!-- group 3 (hidden by default); contype/conaffinity 0: never collide physically,
             used only by mj_geomDistance (MujocoPlant.clearance). -->
        <geom type="capsule" contype="0" conaffinity="0" group="3" rgba="0.2 0.6 0.9 0.35"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="puma_cream" rgba="0.86 0.83 0.74 1" specular="0.3" shininess="0.4"/>
    <material name="puma_dark" rgba="0.22 0.22 0.25 1" specular="0.2" shininess="0.3"/>
    <material name="puma_metal" rgba="0.62 0.64 0.67 1" specular="0.6" shininess="0.8"/>
  </asset>

  <worldbody>
    <!-- Fixed pedestal and trunk base (static, massless: not part of the dynamics). -->
    <body name="base" childclass="puma560">
      <geom name="pedestal_foot" class="visual_dark" type="cylinder" pos="0 0 -0.65"
            size="0.2 0.01"/>
      <geom name="pedestal" class="visual" type="cylinder" pos="0 0 -0.43" size="0.1 0.21"/>
      <geom name="pedestal_ring" class="visual_dark" type="cylinder" pos="0 0 -0.215"
            size="0.105 0.008"/>

      <!-- link 1: MDH i=1, alpha0 = 0, a0 = 0, d1 = 0 -->
      <body name="link1" pos="0 0 0" quat="1 0 0 0">
        <joint name="j1" armature="1.14"/>
        <!-- Armstrong: m1 = 0, Izz1 = 0.35. MuJoCo rejects Ixx + Iyy < Izz, so Ixx = Iyy =
             0.175 (= Izz/2, the smallest admissible value) and a token mass 1e-3 kg at the
             origin. Link 1 only rotates about z1 = z0 through a fixed point, so its mass, COM
             (on the axis) and Ixx, Iyy never enter M(q) or G(q): dynamics unchanged. -->
        <inertial pos="0 0 0" mass="0.001" diaginertia="0.175 0.175 0.35"/>
        <geom name="trunk" class="visual" type="cylinder" pos="0 0 -0.125" size="0.095 0.085"/>
        <geom name="shoulder_housing" class="visual" type="cylinder" fromto="0 -0.13 0 0 0.16 0"
              size="0.1"/>
        <geom name="shoulder_cap" class="visual_dark" type="cylinder"
              fromto="0 -0.14 0 0 -0.13 0" size="0.08"/>

        <!-- link 2: MDH i=2, alpha1 = -pi/2, a1 = 0, d2 = 0.2435 -->
        <body name="link2" pos="0 0.2435 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
          <joint name="j2" armature="4.71"/>
          <inertial pos="0.068 0.006 -0.016" mass="17.4" diaginertia="0.13 0.524 0.539"/>
          <geom name="shoulder_hub" class="visual" type="cylinder" fromto="0 0 -0.085 0 0 0.06"
                size="0.1"/>
          <geom name="upper_arm" class="visual" type="box" pos="0.2 0 -0.01"
                size="0.2 0.075 0.05"/>
          <geom name="upper_arm_cover" class="visual_dark" type="box" pos="0.2 0 0.041"
                size="0.16 0.055 0.002"/>
          <geom name="elbow_hub" class="visual" type="cylinder" fromto="0.4318 0 -0.06 0.4318 0 0.04"
                size="0.075"/>
          <!-- thesis link 2 = segment O2 -> O3; O3 in frame 2 = (a2, 0, d3); radius
               params.LINK_CAPSULE_RADIUS[2] -->
          <geom name="link2_capsule" class="collision" fromto="0 0 0 0.4318 0 -0.0934"
                size="0.075"/>

          <!-- link 3: MDH i=3, alpha2 = 0, a2 = 0.4318, d3 = -0.0934 -->
          <body name="link3" pos="0.4318 0 -0.0934" quat="1 0 0 0">
            <joint name="j3" armature="0.827"/>
            <inertial pos="0 -0.07 0.014" mass="4.8" diaginertia="0.066 0.0125 0.066"/>
            <geom name="elbow" class="visual" type="cylinder" fromto="0 0 -0.045 0 0 0.04"
                  size="0.07"/>
            <geom name="forearm" class="visual" fromto="-0.005 -0.05 0 -0.015 -0.31 0"
                  size="0.05"/>
            <geom name="forearm_end" class="visual_dark" type="cylinder"
                  fromto="-0.016 -0.31 0 -0.018 -0.335 0" size="0.045"/>
            <!-- thesis link 3 = segment O3 -> O4; O4 in frame 3 = (a3, -d4, 0); radius
                 params.LINK_CAPSULE_RADIUS[3] -->
            <geom name="link3_capsule" class="collision" fromto="0 0 0 -0.0203 -0.4331 0"
                  size="0.05"/>

            <!-- link 4: MDH i=4, alpha3 = +pi/2, a3 = -0.0203, d4 = 0.4331 -->
            <body name="link4" pos="-0.0203 -0.4331 0" quat="0.7071067811865476 0.7071067811865476 0 0">
              <joint name="j4" armature="0.2"/>
              <inertial pos="0 0 -0.019" mass="0.82" diaginertia="0.0018 0.0018 0.0013"/>
              <geom name="wrist_roll" class="visual" type="cylinder" fromto="0 0 -0.098 0 0 -0.035"
                    size="0.04"/>
              <geom name="wrist_fork" class="visual" type="box" pos="0 0 -0.03"
                    size="0.03 0.045 0.012"/>

              <!-- link 5: MDH i=5, alpha4 = -pi/2, a4 = 0, d5 = 0 -->
              <body name="link5" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
                <joint name="j5" armature="0.179"/>
                <inertial pos="0 0 0" mass="0.34" diaginertia="0.0003 0.0003 0.0004"/>
                <geom name="wrist_pitch" class="visual_dark" type="cylinder"
                      fromto="0 0 -0.042 0 0 0.042" size="0.028"/>

                <!-- link 6: MDH i=6, alpha5 = +pi/2, a5 = 0, d6 = 0 -->
                <body name="link6" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                  <joint name="j6" armature="0.193"/>
                  <inertial pos="0 0 0.032" mass="0.09" diaginertia="0.00015 0.00015 0.00004"/>
                  <geom name="wrist_cup" class="visual" type="cylinder" fromto="0 0 0.012 0 0 0.038"
                        size="0.026"/>
                  <geom name="flange" class="visual_metal" type="cylinder"
                        fromto="0 0 0.038 0 0 0.05625" size="0.032"/>
                  <!-- shaft from the flange face to the tool point; MujocoPlant resizes it
                       (and hides it when tool_length <= the flange length). -->
                  <geom name="tool_shaft" class="visual_metal" type="cylinder" pos="0 0 0.075"
                        size="0.01 0.01875" rgba="0.62 0.64 0.67 0"/>
                  <!-- tool point T: (0, 0, l6) in frame 6, l6 = params.DEFAULT_TOOL_LENGTH;
                       moved by MujocoPlant when tool_length differs. -->
                  <site name="tool" pos="0 0 0.05625" type="sphere" size="0.008" group="2"/>
                  <!-- massless body whose inertial frame is the tool point: the payload
                       weight is the constant xfrc_applied = (0, 0, -W, 0, 0, 0) on it. -->
                  <body name="payload" pos="0 0 0.05625">
                    <inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- joint torques (N m), ctrlrange = +-params.TORQUE_LIMITS ("couples max toleres") -->
  <actuator>
    <motor name="motor1" class="puma560" joint="j1" ctrlrange="-97.6 97.6"/>
    <motor name="motor2" class="puma560" joint="j2" ctrlrange="-107.36 107.36"/>
    <motor name="motor3" class="puma560" joint="j3" ctrlrange="-89.4 89.4"/>
    <motor name="motor4" class="puma560" joint="j4" ctrlrange="-24.2 24.2"/>
    <motor name="motor5" class="puma560" joint="j5" ctrlrange="-20.1 20.1"/>
    <motor name="motor6" class="puma560" joint="j6" ctrlrange="-21.3 21.3"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.6 2.4 0 1.3 0" ctrl="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
