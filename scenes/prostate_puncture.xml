<!--
  Virtual prototype of the prostate puncture robot (paper Fig. 4), SI units.

  Puncture axis: world +x. Labels are the paper's:
    1 fixed base ............................ world body geom "base"
    2 limit switch .......................... range of joint "feed" (enforced by the feed controller)
    3 prostate phantom (target inside) ...... body "tissue", slide joint "tissue", sites "surface", "target"
    4 outer puncture needle, 18G (D 1.27 mm)  body "outer_needle", capsule geom, site "tip"
    5 outer-needle rotating motor ........... hinge "rotation" + position actuator "rotation_motor"
    6 six-axis force sensor ................. force/torque sensors on site "hub"
    7 inner needle (pushes the seed) ........ body "inner_needle", slide "inner", locked by "inner_motor"
    8 linear displacement sensor ............ jointpos sensor "displacement" on "feed"
    9, 10 inner/outer needle drive motors ... position actuators "inner_motor", "feed_motor"
  The Kelvin tissue is the slide joint "tissue": stiffness = k (N/m), damping = c (N*s/m),
  damping integrated implicitly by the Euler integrator. The tissue is a lumped block: the
  target moves one-to-one with the tissue deformation. The feed and rotation actuators' gains
  are set by axial_jax from the drive model (natural frequency and damping ratio); the values
  here only make the file simulate on its own. Contacts and constraints are off: the
  needle-tissue force is computed in the loop and applied as external forces.

  <custom> holds the phantom's needle-tissue interaction (SI). axial_jax reads it as the
  scene's default configuration; a scene of another tissue sets its own values here.
-->
<mujoco model="prostate_puncture">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 0">
    <flag contact="disable" constraint="disable"/>
  </option>

  <custom>
    <!-- tissue rupture (end of extrusion) when the tip force reaches this, N -->
    <numeric name="puncture_force" data="1.5"/>
    <!-- cutting force at the tip while the needle advances in the tissue, N (0.25: calibrated with the
         trial presets so the direct positioning and depth experiments land on the paper's Figs. 16-17) -->
    <numeric name="cutting_force" data="0.25"/>
    <!-- local stiffness of the tissue ahead of the tip, N/m (ours) -->
    <numeric name="tip_stiffness" data="5000"/>
    <!-- LuGre friction per unit inserted length (calibrated to the paper's velocity study, Figs. 10-12;
         derivations in axial_jax/friction.py, Friction). Coulomb and stiction levels, N/m:
         stiction = mu*p_n*pi*D with mu = 0.34, p_n = 170 kPa, D = 1.27 mm -->
    <numeric name="friction_coulomb" data="30"/>
    <numeric name="friction_static" data="230"/>
    <!-- Stribeck velocity, m/s: v_opt/vs = 2 puts the optimum on the curve's stiff tail -->
    <numeric name="stribeck_velocity" data="0.0062"/>
    <!-- bristle stiffness, bristle damping, viscous coefficient, per unit length: N/m^2, N*s/m^2, N*s/m^2.
         sigma0, sigma1 explicit at dt = 1 ms: at 80 mm in c = 100 N*s/m, l*sigma0*dt/c = l*sigma1/c = 0.08;
         sigma2 (implicit) sets the optimum velocity, 12.5 mm/s at 50 mm -->
    <numeric name="bristle_stiffness" data="1e5"/>
    <numeric name="bristle_damping" data="100"/>
    <numeric name="viscous_friction" data="6000"/>
  </custom>

  <default>
    <geom contype="0" conaffinity="0"/>
  </default>

  <worldbody>
    <geom name="base" type="box" pos="0.15 0 0" size="0.2 0.06 0.005" rgba="0.5 0.5 0.5 1"/>

    <body name="carriage" pos="0 0 0.05">
      <joint name="feed" type="slide" axis="1 0 0" range="0 0.14" armature="98.7"/>
      <geom name="carriage" type="box" size="0.02 0.03 0.02" mass="0.5" rgba="0.3 0.4 0.6 1"/>

      <body name="outer_needle" pos="0.02 0 0">
        <joint name="rotation" type="hinge" axis="1 0 0" armature="1e-4"/>
        <geom name="outer_needle" type="capsule" fromto="0 0 0 0.2 0 0" size="0.000635" mass="0.005"
              rgba="0.8 0.8 0.85 1"/>
        <site name="hub" pos="0 0 0"/>
        <site name="tip" pos="0.2 0 0"/>
      </body>

      <body name="inner_needle" pos="0.02 0 0">
        <joint name="inner" type="slide" axis="1 0 0" range="0 0.02" armature="0.1"/>
        <geom name="inner_needle" type="capsule" fromto="0 0 0 0.19 0 0" size="0.0004" mass="0.002"
              rgba="0.9 0.7 0.2 1"/>
      </body>
    </body>

    <body name="tissue" pos="0.30 0 0.05">
      <joint name="tissue" type="slide" axis="1 0 0" stiffness="2165" damping="754"/>
      <geom name="phantom" type="box" size="0.06 0.04 0.04" mass="0.01" rgba="0.9 0.5 0.5 0.5"/>
      <site name="surface" pos="-0.06 0 0"/>
      <site name="target" pos="0 0 0" size="0.002" rgba="1 0 0 1"/>
    </body>
  </worldbody>

  <actuator>
    <position name="feed_motor" joint="feed" kp="9.7e6" kv="43000"/>
    <position name="rotation_motor" joint="rotation" kp="3.55" kv="0.026"/>
    <position name="inner_motor" joint="inner" kp="1000" kv="20"/>
  </actuator>

  <sensor>
    <jointpos name="displacement" joint="feed"/>
    <force name="hub_force" site="hub"/>
    <torque name="hub_torque" site="hub"/>
    <jointpos name="deformation" joint="tissue"/>
    <framepos name="target" objtype="site" objname="target"/>
  </sensor>
</mujoco>
