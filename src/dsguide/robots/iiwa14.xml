<!--
  A KUKA LBR iiwa 14 R820 for dsguide, written by the dsguide project from the arm's published
  kinematics (no meshes, no vendor files): joint offsets 0.36 m (base to A2), 0.42 m (A2 to A4),
  0.40 m (A4 to A6) and 0.126 m (A6 to the flange); joint limits +-170, 120, 170, 120, 170, 120,
  175 degrees; torque limits 320, 320, 176, 176, 110, 40, 40 N m. Links are capsules; the link masses
  (about 17.5 kg in all) are estimates that add up to a plausible moving mass, not KUKA data.
  The tool is a thin stylus whose tip is the end-effector sphere of the scene (site "tip"); its
  length is 0.15 m beyond the flange (docs/hardware.md). Frame: the robot base, x forward, z up.
  Collision classes: robot geoms contype 1 / conaffinity 0 (they never touch each other), scene
  geoms contype 0 / conaffinity 1 (added by dsguide.robots.MujocoArm).
-->
<mujoco model="iiwa14 (dsguide)">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint armature="0.1" damping="0.5" limited="true"/>
    <geom type="capsule" contype="1" conaffinity="0" condim="1" rgba="0.93 0.48 0.12 1"/>
    <default class="link">
      <geom rgba="0.93 0.48 0.12 1"/>
    </default>
    <default class="joint_ring">
      <geom rgba="0.25 0.25 0.28 1"/>
    </default>
  </default>
  <worldbody>
    <light name="top" pos="0.3 0 2.0" dir="0 0 -1"/>
    <body name="link0">
      <geom name="base" class="joint_ring" fromto="0 0 0.02 0 0 0.12" size="0.09" mass="5"/>
      <body name="link1" pos="0 0 0.1575">
        <joint name="A1" axis="0 0 1" range="-170 170"/>
        <geom name="link1" class="link" fromto="0 0 0 0 0 0.2025" size="0.07" mass="4"/>
        <body name="link2" pos="0 0 0.2025">
          <joint name="A2" axis="0 1 0" range="-120 120"/>
          <geom name="link2" class="joint_ring" fromto="0 0 0 0 0 0.2045" size="0.07" mass="4"/>
          <body name="link3" pos="0 0 0.2045">
            <joint name="A3" axis="0 0 1" range="-170 170"/>
            <geom name="link3" class="link" fromto="0 0 0 0 0 0.2155" size="0.065" mass="3"/>
            <body name="link4" pos="0 0 0.2155">
              <joint name="A4" axis="0 -1 0" range="-120 120"/>
              <geom name="link4" class="joint_ring" fromto="0 0 0 0 0 0.1845" size="0.065" mass="2.7"/>
              <body name="link5" pos="0 0 0.1845">
                <joint name="A5" axis="0 0 1" range="-170 170"/>
                <geom name="link5" class="link" fromto="0 0 0 0 0 0.2155" size="0.06" mass="1.7"/>
                <body name="link6" pos="0 0 0.2155">
                  <joint name="A6" axis="0 1 0" range="-120 120"/>
                  <geom name="link6" class="joint_ring" fromto="0 0 0 0 0 0.081" size="0.055" mass="1.8"/>
                  <body name="link7" pos="0 0 0.081">
                    <joint name="A7" axis="0 0 1" range="-175 175"/>
                    <geom name="link7" class="link" fromto="0 0 0 0 0 0.045" size="0.045" mass="0.3"/>
                    <site name="flange" pos="0 0 0.045" size="0.005"/>
                    <body name="tool" pos="0 0 0.045">
                      <geom name="stylus" fromto="0 0 0 0 0 0.14" size="0.006" mass="0.07" rgba="0.3 0.3 0.3 1"/>
                      <geom name="tip" type="sphere" pos="0 0 0.15" size="0.01" mass="0.01" rgba="0.1 0.4 0.9 1"/>
                      <site name="tip" pos="0 0 0.15" size="0.002"/>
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
    <motor name="A1" joint="A1" ctrlrange="-320 320"/>
    <motor name="A2" joint="A2" ctrlrange="-320 320"/>
    <motor name="A3" joint="A3" ctrlrange="-176 176"/>
    <motor name="A4" joint="A4" ctrlrange="-176 176"/>
    <motor name="A5" joint="A5" ctrlrange="-110 110"/>
    <motor name="A6" joint="A6" ctrlrange="-40 40"/>
    <motor name="A7" joint="A7" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
