<!--
  A 12-joint quadruped the size of a small dog (Unitree Go2's joint layout: hip roll,
  hip pitch and knee per leg; 0.54 m long, 0.4 m tall, 10.6 kg), its feet 20 cm apart
  across. The robot of ant_dribble; quadruped_beam.xml and quadruped_pole.xml are its
  variants. Flat feet 4 cm across: on the 0.1 m beam, ball feet made the robot a rigid
  body on two lines, and it tipped off within two seconds of standing.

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
<mujoco model="quadruped">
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
      <freejoint name="root"/>
      <geom type="box" size="0.27 0.05 0.1" mass="6"/>
      <body name="fl_hip_roll" pos="0.22 -0.05 0.1">
        <joint name="fl_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0 -0.03 0" size="0.03" mass="0.3"/>
        <body name="fl_hip_pitch" pos="0 -0.03 0">
          <joint name="fl_hip_pitch" axis="0 0 1" range="-0.8 0.8"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0.05 -0.12 0" size="0.025" mass="0.6"/>
          <body name="fl_knee" pos="0.05 -0.12 0">
            <joint name="fl_knee" axis="0 0 1" range="-0.8 0.8"/>
            <geom class="visual" type="capsule" fromto="0 0 0 -0.05 -0.12 0" size="0.02" mass="0.2"/>
            <geom type="box" pos="-0.05 -0.12 0" size="0.03 0.01 0.02" mass="0.05"/>
          </body>
        </body>
      </body>
      <body name="fr_hip_roll" pos="0.22 -0.05 -0.1">
        <joint name="fr_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0 -0.03 0" size="0.03" mass="0.3"/>
        <body name="fr_hip_pitch" pos="0 -0.03 0">
          <joint name="fr_hip_pitch" axis="0 0 1" range="-0.8 0.8"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0.05 -0.12 0" size="0.025" mass="0.6"/>
          <body name="fr_knee" pos="0.05 -0.12 0">
            <joint name="fr_knee" axis="0 0 1" range="-0.8 0.8"/>
            <geom class="visual" type="capsule" fromto="0 0 0 -0.05 -0.12 0" size="0.02" mass="0.2"/>
            <geom type="box" pos="-0.05 -0.12 0" size="0.03 0.01 0.02" mass="0.05"/>
          </body>
        </body>
      </body>
      <body name="hl_hip_roll" pos="-0.22 -0.05 0.1">
        <joint name="hl_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0 -0.03 0" size="0.03" mass="0.3"/>
        <body name="hl_hip_pitch" pos="0 -0.03 0">
          <joint name="hl_hip_pitch" axis="0 0 1" range="-0.8 0.8"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0.05 -0.12 0" size="0.025" mass="0.6"/>
          <body name="hl_knee" pos="0.05 -0.12 0">
            <joint name="hl_knee" axis="0 0 1" range="-0.8 0.8"/>
            <geom class="visual" type="capsule" fromto="0 0 0 -0.05 -0.12 0" size="0.02" mass="0.2"/>
            <geom type="box" pos="-0.05 -0.12 0" size="0.03 0.01 0.02" mass="0.05"/>
          </body>
        </body>
      </body>
      <body name="hr_hip_roll" pos="-0.22 -0.05 -0.1">
        <joint name="hr_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0 -0.03 0" size="0.03" mass="0.3"/>
        <body name="hr_hip_pitch" pos="0 -0.03 0">
          <joint name="hr_hip_pitch" axis="0 0 1" range="-0.8 0.8"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0.05 -0.12 0" size="0.025" mass="0.6"/>
          <body name="hr_knee" pos="0.05 -0.12 0">
            <joint name="hr_knee" axis="0 0 1" range="-0.8 0.8"/>
            <geom class="visual" type="capsule" fromto="0 0 0 -0.05 -0.12 0" size="0.02" mass="0.2"/>
            <geom type="box" pos="-0.05 -0.12 0" size="0.03 0.01 0.02" mass="0.05"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="fl_hip_roll" joint="fl_hip_roll" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.25 0.25"/>
    <position name="fl_hip_pitch" joint="fl_hip_pitch" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.4 0.4"/>
    <position name="fl_knee" joint="fl_knee" kp="80" kv="2" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
    <position name="fr_hip_roll" joint="fr_hip_roll" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.25 0.25"/>
    <position name="fr_hip_pitch" joint="fr_hip_pitch" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.4 0.4"/>
    <position name="fr_knee" joint="fr_knee" kp="80" kv="2" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
    <position name="hl_hip_roll" joint="hl_hip_roll" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.25 0.25"/>
    <position name="hl_hip_pitch" joint="hl_hip_pitch" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.4 0.4"/>
    <position name="hl_knee" joint="hl_knee" kp="80" kv="2" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
    <position name="hr_hip_roll" joint="hr_hip_roll" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.25 0.25"/>
    <position name="hr_hip_pitch" joint="hr_hip_pitch" kp="80" kv="2" forcerange="-20 20" ctrlrange="-0.4 0.4"/>
    <position name="hr_knee" joint="hr_knee" kp="80" kv="2" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
  </actuator>
</mujoco>
