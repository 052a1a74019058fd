<!--
  MuJoCo's half-cheetah in the x-y plane: a 1 m torso and two 3-joint legs (thigh, shin,
  foot), 14 kg, its torque limits MuJoCo's gears scaled by 0.5. The robot of cheetah_flip.

  The catalog's frame: x forward, y up (gravity along -y), z to the side. The built pose is
  the standing pose, knees bent, so that every joint's range is centred on where the
  neutral command (0) holds it; the task places the torso. Geoms of class "visual" carry
  mass but touch nothing (thighs, shanks above the feet): fewer contacts, cheaper solves.
  The others touch the scene and nothing of the robot (contype 1, conaffinity 0 against a
  floor's 1 and 1, in MuJoCo too). Position servos are PD motors in N m / rad and
  N m s / rad; a servo's ctrlrange is the action's range, within half of the joint's range
  on the legged robots that stand on a beam, a bar or a ball (IsaacLab's 0.25 rad action
  scale for Go2, in effect: with full-range targets, the exploration noise at the start of
  training threw the robot off within a third of a second) and all of it on the cheetah,
  which needs its whole range to flip and cannot fall off anything. Timestep 10 ms, two
  physics steps per 50 Hz control step. MuJoCo needs its implicit integrator for these
  servos' damping at this timestep (with Euler its biped and cheetah blew up within
  0.3 s); rapier's servos are implicit.
  Every joint is damped by 0.1 N m s / rad (the slides by 0.1 N s / m): the robots were
  built and tested on rapier's own default of 0.1 on every hinge, which the model path replaced with
  the files' damping once it read them; without it the quadruped sinks from 0.335 m to
  0.145 m within 3 s on its servos here.
-->
<mujoco model="cheetah">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" gravity="0 -9.81 0" integrator="implicitfast"/>
  <default>
    <geom friction="1" contype="1" conaffinity="0"/>
    <joint damping="0.1"/>
    <default class="visual">
      <geom contype="0" conaffinity="0"/>
    </default>
  </default>
  <worldbody>
    <body name="torso">
      <joint name="rootx" type="slide" axis="1 0 0"/>
      <joint name="rooty" type="slide" axis="0 1 0"/>
      <joint name="rootz" type="hinge" axis="0 0 1"/>
      <geom type="box" size="0.5 0.046 0.046" mass="6.3"/>
      <body name="bthigh" pos="-0.5 0 0">
        <joint name="bthigh" axis="0 0 1" range="-0.8 0.8"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0.1 -0.13 0" size="0.046" mass="1.5"/>
        <body name="bshin" pos="0.1 -0.13 0">
          <joint name="bshin" axis="0 0 1" range="-0.8 0.8"/>
          <geom type="capsule" fromto="0 0 0 -0.14 -0.07 0" size="0.046" mass="1.6"/>
          <body name="bfoot" pos="-0.14 -0.07 0">
            <joint name="bfoot" axis="0 0 1" range="-0.6 0.6"/>
            <geom type="capsule" fromto="0 0 0 0.03 -0.09 0" size="0.046" mass="1.1"/>
          </body>
        </body>
      </body>
      <body name="fthigh" pos="0.5 0 0">
        <joint name="fthigh" axis="0 0 1" range="-0.8 0.8"/>
        <geom class="visual" type="capsule" fromto="0 0 0 -0.07 -0.12 0" size="0.046" mass="1.4"/>
        <body name="fshin" pos="-0.07 -0.12 0">
          <joint name="fshin" axis="0 0 1" range="-0.9 0.9"/>
          <geom type="capsule" fromto="0 0 0 0.065 -0.09 0" size="0.046" mass="1.2"/>
          <body name="ffoot" pos="0.065 -0.09 0">
            <joint name="ffoot" axis="0 0 1" range="-0.5 0.5"/>
            <geom type="capsule" fromto="0 0 0 0.045 -0.07 0" size="0.046" mass="0.9"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="bthigh" joint="bthigh" kp="60" kv="2" forcerange="-60 60" ctrlrange="-0.8 0.8"/>
    <position name="bshin" joint="bshin" kp="60" kv="2" forcerange="-45 45" ctrlrange="-0.8 0.8"/>
    <position name="bfoot" joint="bfoot" kp="60" kv="2" forcerange="-30 30" ctrlrange="-0.6 0.6"/>
    <position name="fthigh" joint="fthigh" kp="60" kv="2" forcerange="-60 60" ctrlrange="-0.8 0.8"/>
    <position name="fshin" joint="fshin" kp="60" kv="2" forcerange="-30 30" ctrlrange="-0.9 0.9"/>
    <position name="ffoot" joint="ffoot" kp="60" kv="2" forcerange="-15 15" ctrlrange="-0.5 0.5"/>
  </actuator>
</mujoco>
