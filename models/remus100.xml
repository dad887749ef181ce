<!--
  REMUS 100 AUV for auv-sim. Provenance of every number: models/README.md.

  Frames: the world is NED (x north, y east, z down; gravity +z) and the body frame is FRD
  (x forward, y starboard, z down) with its origin at the centre of buoyancy (CB), so MuJoCo's
  state is already in SNAME convention and the hydrodynamics need no axis flips.
  Hydrodynamics are NOT modelled by MuJoCo: density/viscosity are 0 (the built-in fluid model is
  off) and auv_sim.vehicle.plant applies Prestero's model through mjcb_passive. The plant overwrites
  mass, CG, inertia and gravity from the coefficient set in use; the values here are the
  prestero-appb defaults so the file also stands alone (tests/test_model.py keeps them equal).
-->
<mujoco model="remus100">
  <compiler angle="radian" inertiafromgeom="false" meshdir="assets"/>
  <!-- RK4 at 10 ms: the step-halving test (docs/physics.md) measures its error. g = W/m = 299/30.48. -->
  <option timestep="0.01" integrator="RK4" gravity="0 0 9.809711" density="0" viscosity="0"/>
  <visual><global offwidth="640" offheight="480"/></visual>

  <asset>
    <!-- Myring hull of revolution, 1.33 m x 0.191 m; written by scripts/make_hull_mesh.py -->
    <mesh name="hull" file="remus100_hull.obj"/>
    <material name="hull" rgba="0.95 0.75 0.1 1"/>
    <material name="fin" rgba="0.15 0.15 0.15 1"/>
  </asset>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <!-- stern planes and rudders: 6.65e-3 m^2 area, 8.57e-2 m span, so 7.76e-2 m chord (Prestero Table 2.2) -->
    <default class="plane"><geom type="box" size="0.0388 0.04285 0.002" material="fin"/></default>
    <default class="rudder"><geom type="box" size="0.0388 0.002 0.04285" material="fin"/></default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 -10" dir="0 0 1" directional="true"/>
    <body name="remus" pos="0 0 0">
      <freejoint name="root"/>
      <!-- m = 30.48 kg, CG 0.0196 m below the CB; inertia about the CG = Table 2.6 (about the CB) minus m z_g^2 -->
      <inertial pos="0 0 0.0196" mass="30.48" diaginertia="0.1652907 3.4382907 3.45"/>
      <geom name="hull" type="mesh" mesh="hull" material="hull"/>
      <site name="cb" pos="0 0 0" size="0.01"/>
      <!-- fins hinge at x_fin = -0.638 m (Prestero Table 2.2), root at the hull radius there (0.046 m);
           the plant sets each fin body's orientation to the actual fin angle (visual only) -->
      <body name="stern_plane_starboard" pos="-0.638 0.046 0"><geom class="plane" pos="0 0.04285 0"/></body>
      <body name="stern_plane_port" pos="-0.638 -0.046 0"><geom class="plane" pos="0 -0.04285 0"/></body>
      <body name="rudder_top" pos="-0.638 0 -0.046"><geom class="rudder" pos="0 0 -0.04285"/></body>
      <body name="rudder_bottom" pos="-0.638 0 0.046"><geom class="rudder" pos="0 0 0.04285"/></body>
    </body>
  </worldbody>
</mujoco>
