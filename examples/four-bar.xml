<!--
  A planar four-bar (Grashof crank-rocker) closed by an <equality><connect>: issue 22's
  side-by-side mechanism. driftlab's own declaration of it is built from the numbers below.

  Plane and gravity: everything moves in the world x-y plane; every hinge turns about +z;
  gravity is (0, -9.81, 0) m/s^2 (along -y, as in driftlab's planar models). Contacts are off.

  Links (uniform thin rods, 1 kg per metre; centre of mass at the middle; moment of inertia
  about the z axis through the centre m L^2 / 12; the axial inertia 1e-4 kg m^2 only keeps the
  inertia matrix positive and never enters planar motion):
    ground   O = (0, 0) to C = (2, 0)            length 2   m   (fixed)
    crank    O to A, length 1   m, mass 1   kg,  I_zz = 1/12           = 0.083333333333333333 kg m^2
    coupler  A to B, length 3   m, mass 3   kg,  I_zz = 3 * 9 / 12     = 2.25                 kg m^2
    rocker   C to B, length 2.5 m, mass 2.5 kg,  I_zz = 2.5 * 6.25 / 12 = 1.3020833333333333  kg m^2
  Grashof: shortest + longest = 1 + 3 = 4 <= 2 + 2.5 = 4.5 and the shortest link is the crank,
  next to the ground: the crank turns fully, the rocker rocks.

  Joints (qpos in this order; each hinge's `ref` is its start angle, so qpos0 is the start):
    crank    hinge at O, qpos = theta, the crank's world angle from +x
    coupler  hinge at A, qpos = phi - theta (relative to the crank), phi the coupler's world angle
    rocker   hinge at C, qpos = psi, the rocker's world angle from +x
  Loop closure: the equality "loop" makes the sites coupler_tip (B on the coupler, 3 m from A)
  and rocker_tip (B on the rocker, 2.5 m from C) coincide: 3 residual components, z always 0.

  Initial state (consistent; MuJoCo's default state mj_resetData, qvel = 0: released at rest):
    theta = pi/2 = 1.5707963267948966, so A = (0, 1)
    B = (x, 2 x - 2.875) with x = (15.5 + sqrt(119.9375)) / 10 = 2.6451598056904755,
        y = 2.4153196113809510 (the upper intersection of |B - A| = 3 and |B - C| = 2.5)
    phi = atan2(B_y - 1, B_x)     = 0.49130077224981720   (coupler qpos phi - theta = -1.0794955545450794)
    psi = atan2(B_y, B_x - 2)     = 1.3097786178893278
  Solver: MuJoCo's defaults (Euler, solref 0.02 1, default solimp), timestep 1 ms; energy on.
-->
<mujoco model="four-bar">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.001" gravity="0 -9.81 0" integrator="Euler">
    <flag contact="disable" energy="enable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 0 1" damping="0" armature="0"/>
    <geom type="capsule" size="0.03" contype="0" conaffinity="0"/>
  </default>

  <worldbody>
    <geom name="ground" type="capsule" fromto="0 0 0  2 0 0" size="0.02" rgba="0.5 0.5 0.5 1"/>
    <site name="O" pos="0 0 0"/>
    <site name="C" pos="2 0 0"/>

    <body name="crank" pos="0 0 0" euler="0 0 1.5707963267948966">
      <joint name="crank" ref="1.5707963267948966"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="1e-4 0.083333333333333333 0.083333333333333333"/>
      <geom fromto="0 0 0  1 0 0" rgba="0.8 0.3 0.3 1"/>
      <site name="A" pos="1 0 0"/>

      <body name="coupler" pos="1 0 0" euler="0 0 -1.0794955545450794">
        <joint name="coupler" ref="-1.0794955545450794"/>
        <inertial pos="1.5 0 0" mass="3" diaginertia="1e-4 2.25 2.25"/>
        <geom fromto="0 0 0  3 0 0" rgba="0.3 0.6 0.3 1"/>
        <site name="coupler_tip" pos="3 0 0"/>
      </body>
    </body>

    <body name="rocker" pos="2 0 0" euler="0 0 1.3097786178893278">
      <joint name="rocker" ref="1.3097786178893278"/>
      <inertial pos="1.25 0 0" mass="2.5" diaginertia="1e-4 1.3020833333333333 1.3020833333333333"/>
      <geom fromto="0 0 0  2.5 0 0" rgba="0.3 0.3 0.8 1"/>
      <site name="rocker_tip" pos="2.5 0 0"/>
    </body>
  </worldbody>

  <equality>
    <connect name="loop" site1="coupler_tip" site2="rocker_tip"/>
  </equality>
</mujoco>
