<!-- Franka Emika Panda, mesh free: primitive visual shapes, one collision geom (the pusher).

     Kinematics: the published modified-DH parameters (Franka Control Interface documentation):
       joint  a [m]     d [m]   alpha [rad]
       1      0         0.333   0
       2      0         0       -pi/2
       3      0         0.316   +pi/2
       4      0.0825    0       +pi/2
       5     -0.0825    0.384   -pi/2
       6      0         0       +pi/2
       7      0.088     0       +pi/2
       flange 0         0.107   0        (hand rotated -pi/4 about the flange z)
     A body frame is RotX(alpha)·TransX(a)·TransZ(d) from its parent: pos = (a, -d sin α, d cos α),
     quat = RotX(alpha); every joint turns about its body's z axis. kinematics.py reads exactly
     these pos/quat/axis attributes (no defaults, no euler), so keep them explicit.
     Inertia: the identified link masses, centres of mass and inertia tensors of Gaz et al. (2019,
     IEEE RA-L, "Dynamic identification of the Franka Emika Panda robot with retrieval of feasible
     parameters using penalty-based optimization"); about the CoM, fullinertia = Ixx Iyy Izz Ixy
     Ixz Iyz. Links 0-7 + hand ≈ 17.4 kg. Limits: Franka datasheet (position, velocity, torque).
     gravcomp="1": the robot compensates gravity itself, as the real Panda's firmware does.

     Robot profile: the joint dynamics (armature, damping, frictionloss), the impedance gains kp/kv,
     the pusher's solref time constant and the cube / push-start position below are overwritten by
     the robot profile when sim/scene.py builds the scene (phypush_data/robot/profiles/
     franka_panda.toml is the default, and the only place to change them). The values written here
     are that default's, so this file also views and compiles on its own; tests/sim/
     test_sim_profile.py checks that the default profile compiles to exactly this MJCF.

     Joint dynamics (armature 0.3 kg·m², damping 4 N·m·s/rad, dry friction 1 N·m on joint 3) are
     calibrated against the real pushes (benchmarks/calibration.py, facts §5): with them the
     simulated contact dip and its recovery time match the real robot's for three cube masses.
     The friction is an effective value (several times the identified Coulomb friction). It matters
     only on joint 3, the joint that barely moves during the push (~9 mrad/s): stuck in static
     friction it stiffens the arm against the impact, as the real arm's shallow, mass-dominated dip
     says it is. On the other joints, which move steadily, a dry friction torque is only absorbed
     into the impedance's steady lag (1 N·m there changed no figure measurably), so it is left out:
     each frictionloss is one more constraint row per step (-17 % step time for six of them).

     Controller: panda-py's "integrated velocity" joint impedance, run inside mj_step by MuJoCo's
     intvelocity actuator: activation q_d integrates the commanded joint speed (clamped to the
     joint range), force = kp (q_d - q) - kv q̇ (damping on the measured speed, not an error),
     clamped to the torque limit. kp and kv are panda-py's defaults (the profile's impedance_kp /
     impedance_kd). -->
<mujoco>
  <default>
    <default class="panda">
      <joint armature="0.3" damping="4" frictionloss="0"/>
      <default class="link_visual">
        <geom contype="0" conaffinity="0" group="1" density="0" type="capsule" size="0.055"
              rgba="0.92 0.92 0.95 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Where the pusher (site "ee") starts, hand pointing down (RotX(pi)): in front of the
         cube face (y = -0.075) by the pad half thickness (5 mm) and a 30 mm gap. A push starts
         in steady motion (controller.steady_motion_start), so at 0.08 m/s the arm moves steadily
         for 0.375 s before contact (the calibration needs >= 0.35 s, facts §5) and the push is no
         longer than the window needs. 35 mm above the table keeps the push well under the
         tipping height a/(2 μ) = 10.7 cm at μ = 0.7. The profile's cube_center_x/y move the cube
         and this site together, so the gap stays 30 mm. -->
    <site name="push_start" pos="0.47 -0.110 0.035" quat="0 1 0 0" size="0.005" group="4"/>

    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom class="link_visual" type="cylinder" size="0.07 0.07" pos="0 0 0.07"/>
      <body name="link1" pos="0 0 0.333" quat="1 0 0 0" gravcomp="1">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
                  fullinertia="0.70337 0.70661 0.0091170 -0.00013900 0.0067720 0.019169"/>
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom class="link_visual" fromto="0 0 -0.19 0 0 0"/>
        <body name="link2" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
                    fullinertia="0.0079620 0.028110 0.025995 -0.0039250 0.010254 0.00070400"/>
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom class="link_visual" fromto="0 0 0 0 -0.2 0"/>
          <body name="link3" pos="0 -0.316 0" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502"
                      fullinertia="0.037242 0.036155 0.010830 -0.0047610 -0.011396 -0.012805"/>
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973" frictionloss="1"/>
            <geom class="link_visual" fromto="0 0 -0.12 0.0825 0 0"/>
            <body name="link4" pos="0.0825 0 0" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454"
                        fullinertia="0.025853 0.019552 0.028323 0.0077960 -0.0013320 0.0086410"/>
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom class="link_visual" fromto="0 0 0 -0.0825 0.2 0"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437"
                          fullinertia="0.035549 0.029474 0.0086270 -0.0021170 -0.0040370 0.00022900"/>
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom class="link_visual" fromto="0 0 -0.2 0 0 0" size="0.045"/>
                <body name="link6" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517"
                            fullinertia="0.0019640 0.0043540 0.0054330 0.00010900 -0.0011580 0.00034100"/>
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom class="link_visual" fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
                    <inertial mass="0.7355220" pos="0.010517 -0.004252 0.061597"
                              fullinertia="0.012516 0.010027 0.0048150 -0.00042800 -0.0011960 -0.00074100"/>
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom class="link_visual" fromto="0 0 -0.05 0 0 0.1" size="0.04"/>
                    <!-- Hand with open fingers, fixed to the flange (0.107 m along link7 z). -->
                    <body name="hand" pos="0 0 0.107" quat="0.9238795325112867 0 0 -0.3826834323650898" gravcomp="1">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <geom class="link_visual" type="box" size="0.025 0.1 0.03" pos="0 0 0.03"/>
                      <geom class="link_visual" type="box" size="0.01 0.01 0.027" pos="0 0.04 0.085"/>
                      <geom class="link_visual" type="box" size="0.01 0.01 0.027" pos="0 -0.04 0.085"/>
                      <!-- Pusher: a flat pad across the open fingertips, 12 cm wide (hand x),
                           1 cm thick (hand y, the push axis), 4 cm tall (hand z). Priority 2
                           beats the cube's 1, so pusher-cube contacts use this friction and
                           this stiffer solref (calibrated, facts §5; its time constant is the profile's
                           pad_solref_timeconst_s). Its mass is in the hand's. -->
                      <geom name="pusher" type="box" size="0.06 0.005 0.02" pos="0 0 0.1034"
                            friction="0.15 0 0" condim="3" priority="2" solref="0.005 1"
                            contype="2" conaffinity="2" density="0" rgba="0.9 0.4 0.1 1"/>
                      <site name="ee" pos="0 0 0.1034" quat="1 0 0 0" size="0.004"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrl = commanded joint speed q̇_d [rad/s] (ctrlrange = velocity limits), activation q_d
         (actrange = joint range), torque = kp (q_d - q) - kv q̇ within forcerange (torque limits). -->
    <intvelocity name="joint1" joint="joint1" kp="600" kv="50" ctrlrange="-2.175 2.175" forcerange="-87 87" actrange="-2.8973 2.8973"/>
    <intvelocity name="joint2" joint="joint2" kp="600" kv="50" ctrlrange="-2.175 2.175" forcerange="-87 87" actrange="-1.7628 1.7628"/>
    <intvelocity name="joint3" joint="joint3" kp="600" kv="50" ctrlrange="-2.175 2.175" forcerange="-87 87" actrange="-2.8973 2.8973"/>
    <intvelocity name="joint4" joint="joint4" kp="600" kv="20" ctrlrange="-2.175 2.175" forcerange="-87 87" actrange="-3.0718 -0.0698"/>
    <intvelocity name="joint5" joint="joint5" kp="250" kv="20" ctrlrange="-2.61 2.61" forcerange="-12 12" actrange="-2.8973 2.8973"/>
    <intvelocity name="joint6" joint="joint6" kp="150" kv="20" ctrlrange="-2.61 2.61" forcerange="-12 12" actrange="-0.0175 3.7525"/>
    <intvelocity name="joint7" joint="joint7" kp="50" kv="10" ctrlrange="-2.61 2.61" forcerange="-12 12" actrange="-2.8973 2.8973"/>
  </actuator>

  <sensor>
    <!-- The pusher's force ON the cube, summed over contact points, world frame. -->
    <contact name="pusher_on_cube" geom1="pusher" geom2="cube" num="1" data="found force"
             reduce="netforce"/>
  </sensor>
</mujoco>
