<!--
  aam-mujoco: a full-scale multirotor eVTOL air taxi, "X8 coaxial": 16 rotors as 8 coaxial pairs on 8 arms
  around a two-seat cabin, built from MuJoCo primitives.

  Class, and the published figures it was checked against
    * Take-off mass 900 kg = the MTOM of the Volocopter VoloCity (900 kg), the production successor of the
      Volocopter 2X (the 2X itself: MTOM 450 kg, 18 rotors, ~9.15 m overall rotor diameter).
    * Rotor span 9.2 m tip to tip (2 x (3.4 m hub radius + 1.2 m rotor radius)): the Volocopter 2X's class.
      The arm layout is the EHang 216's (MTOM ~600 kg, 16 propellers as 8 coaxial pairs, ~5.6 m across);
      this model is that layout scaled up to the 900 kg / 9.2 m class.
    * Cabin 3.5 m x 1.8 m x 1.8 m (two seats); 2.5 m from the skids to the upper rotors.
    * Disc loading: 8 coaxial footprints of pi x 1.2^2 (36.2 m^2) carry 8829 N: 244 N/m^2.

  Mass budget in kg, set on the geoms (the compiler derives mass and inertia; there is no <inertial>):
      cabin shell 120 (hollow capsule), battery 220, two occupants + seats + luggage 200, 8 arms x 12,
      8 motor pods x 22 (two motors each), 16 rotors x 3, 2 skids x 10 + 4 struts x 5       = 900 kg.
  The z of the payload block makes sum(m z) = 0 and the 8-fold symmetry makes x = y = 0: the centre of mass
  is the body origin.  The skids touch the ground 1.50 m below it.
  Compiled inertia about the CoM (body axes): Ixx 1943, Iyy 2013, Izz 3381 kg m^2 (radii of gyration
  1.47 m, 1.50 m, 1.94 m).

  Rotors: 16 site actuators; thrust along the site's +z (gear[0:3] = 0 0 1, gain 1: ctrl is newtons);
  gear[5] = -spin * c_yaw is the reaction torque per newton of thrust, c_yaw = Q/T = 0.1 m (a 2.4 m rotor
  at ~125 rad/s with ~10 m/s induced velocity and a figure of merit ~0.7: Q/T = v_i / (FM * Omega) ~ 0.1 m).
  Spin +1 is counter-clockwise seen from above; each arm carries one rotor of each sense.
  Motor lag: first-order filter on the activation, time constant 0.08 s (dyntype="filter", dynprm).
  Thrust limits: ctrlrange 0..1103.5 N per rotor, 17656 N in all: thrust-to-weight 2.0 at 900 kg.
  Aerodynamic drag: C_d*A = 2.0 m^2 in the custom numeric "drag_area" (aam_mujoco.world applies
  F = -1/2 rho C_d A |v - w| (v - w) at the CoM).

  Rotor power (aam_mujoco.physics.energy, docs/energy.md): the custom numerics "rotor_radius" (1.2 m, the disc
  geoms' radius), "rotor_solidity" (0.08: blade area over disc area, a four-bladed rotor of chord ~0.15 m) and
  "rotor_tip_speed" (150 m/s: 125 rad/s at 1.2 m, as for c_yaw above).

  Geom groups: 1 = structure, collides and is drawn (capsules and the rotor discs, thin cylinders, so that a
  rotor tip touching an obstacle registers); 2 = visual detail (contype = conaffinity = 0, massless);
  3 = hidden collision (the cabin capsule under the fuselage shape); 4 = mass-only blocks (no contacts, hidden).
  The geom count is kept low on purpose: kinematics and broad phase cost ~20-30 ns per geom per step.
  The file holds no world-level objects (no floor, no lights): aam_mujoco.world attaches the body with a prefix.
-->
<mujoco model="evtol">
  <compiler angle="radian" autolimits="true"/>

  <custom>
    <numeric name="drag_area" data="2.0"/>
    <numeric name="rotor_radius" data="1.2"/>
    <numeric name="rotor_solidity" data="0.08"/>
    <numeric name="rotor_tip_speed" data="150"/>
  </custom>

  <asset>
    <material name="paint" rgba="0.94 0.95 0.97 1" specular="0.6" shininess="0.7" reflectance="0.05"/>
    <material name="accent" rgba="0.05 0.33 0.72 1" specular="0.5" shininess="0.6"/>
    <material name="glass" rgba="0.10 0.18 0.26 0.9" specular="0.9" shininess="0.95" reflectance="0.2"/>
    <material name="metal" rgba="0.50 0.52 0.56 1" specular="0.8" shininess="0.8"/>
    <material name="blur" rgba="0.62 0.66 0.72 0.3" specular="0.2"/>
    <material name="skid" rgba="0.20 0.21 0.23 1" specular="0.4"/>
  </asset>

  <default>
    <default class="evtol">
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.02 0.001"/>
      <site type="sphere" size="0.05" rgba="1 0.5 0 1" group="5"/>
      <default class="structure">
        <geom group="1"/>
        <default class="disc">
          <geom type="cylinder" size="1.2 0.03" mass="3" material="blur" castshadow="false"/>
        </default>
      </default>
      <default class="hidden">
        <geom group="3" rgba="0.9 0.3 0.3 0.5"/>
      </default>
      <default class="mass">
        <geom group="4" contype="0" conaffinity="0" rgba="0.3 0.9 0.3 0.5"/>
      </default>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="rotor">
        <general dyntype="filter" dynprm="0.08" actearly="true" gaintype="fixed" gainprm="1" biastype="none"
                 ctrlrange="0 1103.5"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="airframe" childclass="evtol" pos="0 0 1.5">
      <freejoint name="root"/>

      <!-- cabin: hollow capsule (collision + shell mass) under a white fuselage with a tinted canopy -->
      <geom class="hidden" name="cabin" type="capsule" size="0.75" fromto="-0.85 0 0.1 0.85 0 0.1" mass="120"
            shellinertia="true"/>
      <geom class="visual" name="fuselage" type="ellipsoid" size="1.75 0.9 0.9" pos="0 0 0.1" material="paint"/>
      <geom class="visual" name="canopy" type="ellipsoid" size="1.3 0.84 0.68" pos="0.62 0 0.3" material="glass"/>
      <geom class="visual" name="stripe" type="ellipsoid" size="1.77 0.915 0.12" pos="0 0 -0.28" material="accent"/>
      <geom class="visual" name="beacon" type="sphere" size="0.1" pos="-0.35 0 1.0" rgba="1 0.1 0.1 1"/>

      <!-- battery under the floor and the payload block (mass only, inside the cabin) -->
      <geom class="mass" name="battery" type="box" size="0.7 0.5 0.1" pos="0 0 -0.55" mass="220"/>
      <geom class="mass" name="payload" type="box" size="0.45 0.6 0.4" pos="0 0 -0.092" mass="200"/>

      <!-- landing gear: two skids on four struts, upturned tips -->
      <geom class="structure" name="skid_left" type="capsule" size="0.065" fromto="-1.6 1.1 -1.435 1.6 1.1 -1.435"
            mass="10" material="skid"/>
      <geom class="structure" name="skid_right" type="capsule" size="0.065"
            fromto="-1.6 -1.1 -1.435 1.6 -1.1 -1.435" mass="10" material="skid"/>
      <geom class="structure" name="strut0" type="capsule" size="0.055" fromto="0.8 1.1 -1.435 0.55 0.5 -0.555"
            mass="5" material="metal"/>
      <geom class="structure" name="strut1" type="capsule" size="0.055" fromto="-0.8 1.1 -1.435 -0.55 0.5 -0.555"
            mass="5" material="metal"/>
      <geom class="structure" name="strut2" type="capsule" size="0.055" fromto="0.8 -1.1 -1.435 0.55 -0.5 -0.555"
            mass="5" material="metal"/>
      <geom class="structure" name="strut3" type="capsule" size="0.055" fromto="-0.8 -1.1 -1.435 -0.55 -0.5 -0.555"
            mass="5" material="metal"/>
      <geom class="visual" type="capsule" size="0.06" fromto="1.6 1.1 -1.435 1.85 1.1 -1.3" material="skid"/>
      <geom class="visual" type="capsule" size="0.06" fromto="1.6 -1.1 -1.435 1.85 -1.1 -1.3" material="skid"/>

      <!-- eight arms, each with a motor pod that carries a coaxial rotor pair -->
      <geom class="structure" name="arm0" type="capsule" size="0.1" mass="12" material="paint"
            fromto="0.64672 0.26788 0.55 3.14119 1.30112 0.55"/>
      <geom class="structure" name="pod0" type="capsule" size="0.14" mass="22" material="metal"
            fromto="3.14119 1.30112 0.22 3.14119 1.30112 0.88"/>
      <geom class="structure" name="arm1" type="capsule" size="0.1" mass="12" material="paint"
            fromto="0.26788 0.64672 0.55 1.30112 3.14119 0.55"/>
      <geom class="structure" name="pod1" type="capsule" size="0.14" mass="22" material="metal"
            fromto="1.30112 3.14119 0.22 1.30112 3.14119 0.88"/>
      <geom class="structure" name="arm2" type="capsule" size="0.1" mass="12" material="paint"
            fromto="-0.26788 0.64672 0.55 -1.30112 3.14119 0.55"/>
      <geom class="structure" name="pod2" type="capsule" size="0.14" mass="22" material="metal"
            fromto="-1.30112 3.14119 0.22 -1.30112 3.14119 0.88"/>
      <geom class="structure" name="arm3" type="capsule" size="0.1" mass="12" material="paint"
            fromto="-0.64672 0.26788 0.55 -3.14119 1.30112 0.55"/>
      <geom class="structure" name="pod3" type="capsule" size="0.14" mass="22" material="metal"
            fromto="-3.14119 1.30112 0.22 -3.14119 1.30112 0.88"/>
      <geom class="structure" name="arm4" type="capsule" size="0.1" mass="12" material="paint"
            fromto="-0.64672 -0.26788 0.55 -3.14119 -1.30112 0.55"/>
      <geom class="structure" name="pod4" type="capsule" size="0.14" mass="22" material="metal"
            fromto="-3.14119 -1.30112 0.22 -3.14119 -1.30112 0.88"/>
      <geom class="structure" name="arm5" type="capsule" size="0.1" mass="12" material="paint"
            fromto="-0.26788 -0.64672 0.55 -1.30112 -3.14119 0.55"/>
      <geom class="structure" name="pod5" type="capsule" size="0.14" mass="22" material="metal"
            fromto="-1.30112 -3.14119 0.22 -1.30112 -3.14119 0.88"/>
      <geom class="structure" name="arm6" type="capsule" size="0.1" mass="12" material="paint"
            fromto="0.26788 -0.64672 0.55 1.30112 -3.14119 0.55"/>
      <geom class="structure" name="pod6" type="capsule" size="0.14" mass="22" material="metal"
            fromto="1.30112 -3.14119 0.22 1.30112 -3.14119 0.88"/>
      <geom class="structure" name="arm7" type="capsule" size="0.1" mass="12" material="paint"
            fromto="0.64672 -0.26788 0.55 3.14119 -1.30112 0.55"/>
      <geom class="structure" name="pod7" type="capsule" size="0.14" mass="22" material="metal"
            fromto="3.14119 -1.30112 0.22 3.14119 -1.30112 0.88"/>

      <!-- rotor discs (collide; drawn as translucent blur discs) -->
      <geom class="disc" name="disc0" pos="3.14119 1.30112 0.95"/>
      <geom class="disc" name="disc1" pos="3.14119 1.30112 0.15"/>
      <geom class="disc" name="disc2" pos="1.30112 3.14119 0.95"/>
      <geom class="disc" name="disc3" pos="1.30112 3.14119 0.15"/>
      <geom class="disc" name="disc4" pos="-1.30112 3.14119 0.95"/>
      <geom class="disc" name="disc5" pos="-1.30112 3.14119 0.15"/>
      <geom class="disc" name="disc6" pos="-3.14119 1.30112 0.95"/>
      <geom class="disc" name="disc7" pos="-3.14119 1.30112 0.15"/>
      <geom class="disc" name="disc8" pos="-3.14119 -1.30112 0.95"/>
      <geom class="disc" name="disc9" pos="-3.14119 -1.30112 0.15"/>
      <geom class="disc" name="disc10" pos="-1.30112 -3.14119 0.95"/>
      <geom class="disc" name="disc11" pos="-1.30112 -3.14119 0.15"/>
      <geom class="disc" name="disc12" pos="1.30112 -3.14119 0.95"/>
      <geom class="disc" name="disc13" pos="1.30112 -3.14119 0.15"/>
      <geom class="disc" name="disc14" pos="3.14119 -1.30112 0.95"/>
      <geom class="disc" name="disc15" pos="3.14119 -1.30112 0.15"/>

      <!-- navigation lights on the front arms: red port (left), green starboard (right) -->
      <geom class="visual" type="sphere" size="0.12" pos="3.1412 1.3011 0.55" rgba="1 0.05 0.05 1"/>
      <geom class="visual" type="sphere" size="0.12" pos="3.1412 -1.3011 0.55" rgba="0.05 1 0.1 1"/>

      <!-- rotor hubs: each rotor thrusts along +z of its site -->
      <site name="rotor0" pos="3.14119 1.30112 0.95"/>         <!-- arm 0 upper, spins +z -->
      <site name="rotor1" pos="3.14119 1.30112 0.15"/>         <!-- arm 0 lower, spins -z -->
      <site name="rotor2" pos="1.30112 3.14119 0.95"/>         <!-- arm 1 upper, spins -z -->
      <site name="rotor3" pos="1.30112 3.14119 0.15"/>         <!-- arm 1 lower, spins +z -->
      <site name="rotor4" pos="-1.30112 3.14119 0.95"/>        <!-- arm 2 upper, spins +z -->
      <site name="rotor5" pos="-1.30112 3.14119 0.15"/>        <!-- arm 2 lower, spins -z -->
      <site name="rotor6" pos="-3.14119 1.30112 0.95"/>        <!-- arm 3 upper, spins -z -->
      <site name="rotor7" pos="-3.14119 1.30112 0.15"/>        <!-- arm 3 lower, spins +z -->
      <site name="rotor8" pos="-3.14119 -1.30112 0.95"/>       <!-- arm 4 upper, spins +z -->
      <site name="rotor9" pos="-3.14119 -1.30112 0.15"/>       <!-- arm 4 lower, spins -z -->
      <site name="rotor10" pos="-1.30112 -3.14119 0.95"/>      <!-- arm 5 upper, spins -z -->
      <site name="rotor11" pos="-1.30112 -3.14119 0.15"/>      <!-- arm 5 lower, spins +z -->
      <site name="rotor12" pos="1.30112 -3.14119 0.95"/>       <!-- arm 6 upper, spins +z -->
      <site name="rotor13" pos="1.30112 -3.14119 0.15"/>       <!-- arm 6 lower, spins -z -->
      <site name="rotor14" pos="3.14119 -1.30112 0.95"/>       <!-- arm 7 upper, spins -z -->
      <site name="rotor15" pos="3.14119 -1.30112 0.15"/>       <!-- arm 7 lower, spins +z -->

      <!-- chase camera: 24 m behind and 8 m above; follows the position, not the attitude -->
      <camera name="chase" mode="track" pos="-24 0 8" xyaxes="0 -1 0 0.3162 0 0.9487" fovy="50"/>
    </body>
  </worldbody>

  <actuator>
    <general name="rotor0" class="rotor" site="rotor0" gear="0 0 1 0 0 -0.1"/>
    <general name="rotor1" class="rotor" site="rotor1" gear="0 0 1 0 0 0.1"/>
    <general name="rotor2" class="rotor" site="rotor2" gear="0 0 1 0 0 0.1"/>
    <general name="rotor3" class="rotor" site="rotor3" gear="0 0 1 0 0 -0.1"/>
    <general name="rotor4" class="rotor" site="rotor4" gear="0 0 1 0 0 -0.1"/>
    <general name="rotor5" class="rotor" site="rotor5" gear="0 0 1 0 0 0.1"/>
    <general name="rotor6" class="rotor" site="rotor6" gear="0 0 1 0 0 0.1"/>
    <general name="rotor7" class="rotor" site="rotor7" gear="0 0 1 0 0 -0.1"/>
    <general name="rotor8" class="rotor" site="rotor8" gear="0 0 1 0 0 -0.1"/>
    <general name="rotor9" class="rotor" site="rotor9" gear="0 0 1 0 0 0.1"/>
    <general name="rotor10" class="rotor" site="rotor10" gear="0 0 1 0 0 0.1"/>
    <general name="rotor11" class="rotor" site="rotor11" gear="0 0 1 0 0 -0.1"/>
    <general name="rotor12" class="rotor" site="rotor12" gear="0 0 1 0 0 -0.1"/>
    <general name="rotor13" class="rotor" site="rotor13" gear="0 0 1 0 0 0.1"/>
    <general name="rotor14" class="rotor" site="rotor14" gear="0 0 1 0 0 0.1"/>
    <general name="rotor15" class="rotor" site="rotor15" gear="0 0 1 0 0 -0.1"/>
  </actuator>
</mujoco>
