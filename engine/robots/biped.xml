<!--
  An 8-joint biped (hip roll, hip pitch, knee, ankle pitch per leg; 0.7 m tall, 8.2 kg)
  facing +z, so that walking sideways is walking along x. Box feet. The robot of
  biped_tightrope.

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
<mujoco model="biped">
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
      <geom type="box" size="0.1 0.12 0.06" mass="5"/>
      <body name="l_hip_roll" pos="0.07 -0.12 0">
        <joint name="l_hip_roll" axis="0 0 1" range="-0.5 0.5"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0 -0.03 0" size="0.03" mass="0.2"/>
        <body name="l_hip_pitch" pos="0 -0.03 0">
          <joint name="l_hip_pitch" axis="1 0 0" range="-0.8 0.8"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 -0.2 0.04" size="0.03" mass="0.8"/>
          <body name="l_knee" pos="0 -0.2 0.04">
            <joint name="l_knee" axis="1 0 0" range="-0.8 0.8"/>
            <geom type="capsule" fromto="0 0 0 0 -0.2 -0.04" size="0.025" mass="0.4"/>
            <body name="l_ankle" pos="0 -0.2 -0.04">
              <joint name="l_ankle" axis="1 0 0" range="-0.5 0.5"/>
              <geom type="box" pos="0 -0.03 0.02" size="0.03 0.015 0.07" mass="0.2"/>
            </body>
          </body>
        </body>
      </body>
      <body name="r_hip_roll" pos="-0.07 -0.12 0">
        <joint name="r_hip_roll" axis="0 0 1" range="-0.5 0.5"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0 -0.03 0" size="0.03" mass="0.2"/>
        <body name="r_hip_pitch" pos="0 -0.03 0">
          <joint name="r_hip_pitch" axis="1 0 0" range="-0.8 0.8"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 -0.2 0.04" size="0.03" mass="0.8"/>
          <body name="r_knee" pos="0 -0.2 0.04">
            <joint name="r_knee" axis="1 0 0" range="-0.8 0.8"/>
            <geom type="capsule" fromto="0 0 0 0 -0.2 -0.04" size="0.025" mass="0.4"/>
            <body name="r_ankle" pos="0 -0.2 -0.04">
              <joint name="r_ankle" axis="1 0 0" range="-0.5 0.5"/>
              <geom type="box" pos="0 -0.03 0.02" size="0.03 0.015 0.07" mass="0.2"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="l_hip_roll" joint="l_hip_roll" kp="40" kv="1" forcerange="-25 25" ctrlrange="-0.25 0.25"/>
    <position name="l_hip_pitch" joint="l_hip_pitch" kp="40" kv="1" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
    <position name="l_knee" joint="l_knee" kp="40" kv="1" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
    <position name="l_ankle" joint="l_ankle" kp="40" kv="1" forcerange="-15 15" ctrlrange="-0.25 0.25"/>
    <position name="r_hip_roll" joint="r_hip_roll" kp="40" kv="1" forcerange="-25 25" ctrlrange="-0.25 0.25"/>
    <position name="r_hip_pitch" joint="r_hip_pitch" kp="40" kv="1" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
    <position name="r_knee" joint="r_knee" kp="40" kv="1" forcerange="-25 25" ctrlrange="-0.4 0.4"/>
    <position name="r_ankle" joint="r_ankle" kp="40" kv="1" forcerange="-15 15" ctrlrange="-0.25 0.25"/>
  </actuator>
</mujoco>
