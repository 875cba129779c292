<!--
  ICARL truck and trailer: a 7 in wheelbase truck backing an 11 in one-axle trailer.

  Units: SI (metres, kilograms, seconds, radians in joint values; the
  angle="degree" compiler flag applies to ranges and euler attributes only).
  1 in = 0.0254 m. Parameters and sources: README.md beside this file.

  Kinematic structure (matches the spec's on-axle hitch):
    truck (free joint) - body origin at the rear-axle midpoint, which is the hitch point
      rear_left/right_wheel      driven through the open differential tendon
      steering_link (steering)   the bicycle-equivalent steering angle phi, servo driven
        front_left/right_knuckle tied to phi by Ackermann polynomials (equality)
      trailer (hitch)            passive vertical hinge; jointpos = truck heading - trailer heading
        trailer_left/right_wheel passive
    goal (mocap)                 placed per trial by the rig
-->
<mujoco model="truck_trailer">
  <compiler angle="degree" autolimits="true"/>

  <!-- Slip: elliptic cones with a high impratio make the frictional constraint
       much stiffer than the normal one (MuJoCo modelling guide, "Preventing
       slip"). The guide's other remedy, the noslip pass, was measured to change
       no fidelity figure by more than 0.1 in while costing 15 % of the speed
       (docs/fidelity.md), so it is off; set noslip_iterations to try it. -->
  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="10"
          noslip_iterations="0" solver="Newton" iterations="50" tolerance="1e-10"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.28 0.3" rgb2="0.35 0.38 0.4"
             width="256" height="256" mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="grid" texture="grid" texrepeat="20 20" reflectance="0"/>
    <material name="truck" rgba="0.8 0.2 0.15 1"/>
    <material name="trailer" rgba="0.15 0.35 0.8 1"/>
    <material name="tyre" rgba="0.08 0.08 0.08 1"/>
    <material name="goal" rgba="0.1 0.8 0.2 0.6"/>
  </asset>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" density="0"/>
    </default>
    <default class="body_mass">
      <!-- Chassis boxes carry the mass but never touch anything: only wheels contact the ground. -->
      <geom contype="0" conaffinity="0" group="2"/>
    </default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0" damping="1e-6"/>
      <!-- A sphere gives one well-conditioned contact point per wheel; no torsional
           (condim 3) friction, so steering a wheel in place meets no scrub. -->
      <geom type="sphere" size="0.0254" mass="0.03" condim="3" solref="0.01 1" friction="1.0 0.005 0.0001"
            contype="1" conaffinity="0" group="3" priority="1"/>
      <default class="tyre">
        <geom type="cylinder" size="0.0254 0.0095" zaxis="0 1 0" material="tyre"
              contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
    </default>
    <default class="knuckle">
      <joint type="hinge" axis="0 0 1" range="-70 70" damping="1e-3" armature="1e-5"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="5 5 0.1" material="grid" friction="1.0 0.005 0.0001"
          contype="0" conaffinity="1"/>
    <camera name="top" pos="-0.9 0 3.2" xyaxes="1 0 0 0 1 0" fovy="45"/>

    <body name="goal" mocap="true" pos="-1.8288 0 0">
      <geom name="goal_marker" class="visual" type="cylinder" size="0.0762 0.0005" material="goal"/>
      <site name="goal" size="0.005"/>
    </body>

    <body name="truck" pos="0.2794 0 0.0254">
      <freejoint name="truck_root"/>
      <camera name="chase" mode="track" pos="0.55 0 0.35" xyaxes="0 1 0 -0.5 0 0.87" fovy="60"/>
      <geom name="truck_chassis" class="body_mass" type="box" size="0.11 0.05 0.015"
            pos="0.089 0 0.025" mass="0.6" material="truck"/>
      <site name="hitch" size="0.006" rgba="1 1 0 1"/>

      <body name="rear_left_wheel" pos="0 0.0635 0">
        <joint name="rear_left_wheel" class="wheel" armature="1e-4"/>
        <geom name="rear_left_wheel" class="wheel"/>
        <geom name="rear_left_tyre" class="tyre"/>
      </body>
      <body name="rear_right_wheel" pos="0 -0.0635 0">
        <joint name="rear_right_wheel" class="wheel" armature="1e-4"/>
        <geom name="rear_right_wheel" class="wheel"/>
        <geom name="rear_right_tyre" class="tyre"/>
      </body>

      <!-- The steering servo turns this massless-in-effect link; its joint angle is
           the bicycle-model steering angle phi of the spec. -->
      <body name="steering_link" pos="0.1778 0 0">
        <joint name="steering" type="hinge" axis="0 0 1" range="-45 45" damping="0.03" armature="1e-4"/>
        <inertial pos="0 0 0" mass="0.001" diaginertia="1e-7 1e-7 1e-7"/>
      </body>
      <body name="front_left_knuckle" pos="0.1778 0.0635 0">
        <joint name="front_left_steer" class="knuckle"/>
        <inertial pos="0 0 0" mass="0.005" diaginertia="1e-7 1e-7 1e-7"/>
        <body name="front_left_wheel">
          <joint name="front_left_wheel" class="wheel"/>
          <geom name="front_left_wheel" class="wheel"/>
          <geom name="front_left_tyre" class="tyre"/>
        </body>
      </body>
      <body name="front_right_knuckle" pos="0.1778 -0.0635 0">
        <joint name="front_right_steer" class="knuckle"/>
        <inertial pos="0 0 0" mass="0.005" diaginertia="1e-7 1e-7 1e-7"/>
        <body name="front_right_wheel">
          <joint name="front_right_wheel" class="wheel"/>
          <geom name="front_right_wheel" class="wheel"/>
          <geom name="front_right_tyre" class="tyre"/>
        </body>
      </body>

      <!-- Hitch on the rear-axle midpoint. Axis -z so that the joint angle is
           truck heading minus trailer heading, the spec's hitch angle. The range
           is the mechanical stop, beyond the task's 90 deg failure bound. -->
      <body name="trailer">
        <joint name="hitch" type="hinge" axis="0 0 -1" range="-120 120" damping="1e-4"/>
        <geom name="trailer_tongue" class="body_mass" type="box" size="0.07 0.006 0.004"
              pos="-0.07 0 0.02" mass="0.02" material="trailer"/>
        <geom name="trailer_bed" class="body_mass" type="box" size="0.07 0.05 0.01"
              pos="-0.2494 0 0.03" mass="0.2" material="trailer"/>
        <site name="trailer_reference" pos="-0.2794 0 0" size="0.006" rgba="1 0 1 1"/>
        <body name="trailer_left_wheel" pos="-0.2794 0.0635 0">
          <joint name="trailer_left_wheel" class="wheel"/>
          <geom name="trailer_left_wheel" class="wheel"/>
          <geom name="trailer_left_tyre" class="tyre"/>
        </body>
        <body name="trailer_right_wheel" pos="-0.2794 -0.0635 0">
          <joint name="trailer_right_wheel" class="wheel"/>
          <geom name="trailer_right_wheel" class="wheel"/>
          <geom name="trailer_right_tyre" class="tyre"/>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Open differential (the rear wheel joints carry the drive motor's rotor
       inertia, reflected through the gearbox, as armature): the drive acts on the mean of the rear wheel angles and
       splits its torque equally, so the wheels may turn at different rates in a curve. -->
  <tendon>
    <fixed name="rear_differential">
      <joint joint="rear_left_wheel" coef="0.5"/>
      <joint joint="rear_right_wheel" coef="0.5"/>
    </fixed>
  </tendon>

  <!-- Ackermann linkage: each knuckle angle is a quartic in phi, least-squares fit
       over +-45 deg to cot(delta) = cot(phi) -+ track / (2 wheelbase) for the
       7 in wheelbase and 5 in track (max error 0.2 deg; tests/test_mujoco_model.py). -->
  <equality>
    <joint name="ackermann_left" joint1="front_left_steer" joint2="steering"
           polycoef="0 1.00878 0.361592 0.0579997 -0.1065" solref="0.01 1"/>
    <joint name="ackermann_right" joint1="front_right_steer" joint2="steering"
           polycoef="0 1.00878 -0.361592 0.0579997 0.1065" solref="0.01 1"/>
  </equality>

  <actuator>
    <!-- Hobby-servo-like: the setpoint (act) is integrated from a slew-rate command
         (ctrl, rad/s) and held within the +-45 deg steering limit (actrange is
         not converted by angle="degree", so it is written in radians); a PD position
         loop tracks it with a stall torque of 0.3 N m. The rig sets ctrl so the
         setpoint reaches its target at the configured slew rate. -->
    <intvelocity name="steering" joint="steering" kp="2" actrange="-0.7853981634 0.7853981634"
                 ctrlrange="-6.9813 6.9813" forcerange="-0.3 0.3"/>
    <!-- Drive motor: velocity servo on the differential, rad/s of mean wheel speed.
         -5 rad/s x 0.0254 m = -0.127 m/s = the spec's -5 in/s. -->
    <velocity name="drive" tendon="rear_differential" kv="0.1" ctrlrange="-20 20" forcerange="-0.5 0.5"/>
  </actuator>

  <sensor>
    <jointpos name="hitch_angle" joint="hitch"/>
    <jointpos name="steering_angle" joint="steering"/>
    <framepos name="hitch_pos" objtype="site" objname="hitch"/>
    <framexaxis name="truck_xaxis" objtype="site" objname="hitch"/>
    <framepos name="trailer_pos" objtype="site" objname="trailer_reference"/>
    <framexaxis name="trailer_xaxis" objtype="site" objname="trailer_reference"/>
    <framepos name="goal_pos" objtype="site" objname="goal"/>
  </sensor>
</mujoco>
