<?xml version="1.0"?>
<!--
  quad_x: F450-class X quadrotor, 1.4 kg
  Frames: JSBSim structural frame in this file (x aft, y right, z up); mavfleet converts to
  body FRD at the sitl boundary. Rotor numbering follows PX4's quad X: 1 front right, 2 rear left,
  3 front left, 4 rear right; 1 and 2 spin counter-clockwise seen from above.
  Sources:
  - mass and inertia: JSBSim's F450 example airframe (1.4 kg, Ixx = Iyy = 0.019, Izz = 0.0252 kg m^2).
  - rotors: DJI E305 (2312E 960 KV, 9450 props) published figures: 400 g recommended lift per
    rotor, 850 g maximum; RPMLift 5600 rpm at 350 g and rpm-max 8700 rpm follow F = k rpm^2.
  - reaction torque: torque/thrust = 0.0157 m for a 9x4.5 in prop (UIUC propeller database,
    static CT 0.11, CP 0.045), so 0.054 N m at 3.43 N.
  - motor time constant 20 ms: between PX4 Gazebo iris timeConstantUp (12.5 ms) and Down (25 ms).
  - drag: linear rotor drag 0.25 N/(m/s) horizontally (order of the rotor-drag coefficients
    identified for 1-2 kg quadrotors), body Cd*A 0.02 m^2.
-->
<fdm_config name="quad_x" version="2.0" release="BETA">
  <fileheader>
    <author>mavfleet</author>
    <description>F450-class X quadrotor, 1.4 kg</description>
  </fileheader>

  <metrics>
    <wingarea unit="M2">0.05</wingarea>
    <wingspan unit="M">0.45</wingspan>
    <chord unit="M">0.1</chord>
    <location name="AERORP" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <location name="EYEPOINT" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <location name="VRP" unit="M"><x>0</x><y>0</y><z>0</z></location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2">0.019</ixx>
    <iyy unit="KG*M2">0.019</iyy>
    <izz unit="KG*M2">0.0252</izz>
    <emptywt unit="KG">1.4</emptywt>
    <location name="CG" unit="M"><x>0</x><y>0</y><z>0</z></location>
    <!-- A payload at the CG, weightless unless a scenario sets mass_scale: the autopilot keeps the
         nominal mass above, so the vehicle flies with a mass it does not know. -->
    <pointmass name="payload">
      <weight unit="KG">0</weight>
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
    </pointmass>
  </mass_balance>

  <!-- Four stiff, well-damped legs: static deflection about 1 mm, no rebound. -->
  <ground_reactions>
    <contact type="STRUCTURE" name="leg-front-right">
      <location unit="M"><x>-0.15</x><y>0.15</y><z>-0.1</z></location>
      <static_friction>1.0</static_friction>
      <dynamic_friction>0.8</dynamic_friction>
      <spring_coeff unit="N/M">3000</spring_coeff>
      <damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="leg-rear-left">
      <location unit="M"><x>0.15</x><y>-0.15</y><z>-0.1</z></location>
      <static_friction>1.0</static_friction>
      <dynamic_friction>0.8</dynamic_friction>
      <spring_coeff unit="N/M">3000</spring_coeff>
      <damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="leg-front-left">
      <location unit="M"><x>-0.15</x><y>-0.15</y><z>-0.1</z></location>
      <static_friction>1.0</static_friction>
      <dynamic_friction>0.8</dynamic_friction>
      <spring_coeff unit="N/M">3000</spring_coeff>
      <damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="leg-rear-right">
      <location unit="M"><x>0.15</x><y>0.15</y><z>-0.1</z></location>
      <static_friction>1.0</static_friction>
      <dynamic_friction>0.8</dynamic_friction>
      <spring_coeff unit="N/M">3000</spring_coeff>
      <damping_coeff unit="N/M/SEC">80</damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion/>

  <system file="rotors.xml"/>

  <external_reactions>
    <!-- The rotors (their parameters and motor lag in rotors.xml). Thrust along -z body, F = k * rpm^2 with
         k = MassLift * g / RPMLift^2 (Benini et al. 2012, sec. 2.2), in lbf. Reaction torque about body z
         (FRD, positive yaw right), the sum over the rotors of -spin * k_m * rpm^2, k_m = torque_lift /
         RPMLift^2, in lbf ft. As the functions of the forces, JSBSim computes them where it applies them: as
         FCS components writing the magnitudes, a physics step took 4 % more instructions. Each rotor's k and k_m
         are written as numbers from its entries in rotors.xml (sitl.airframe checks that they are): computed from
         the table's properties, JSBSim squared rpm and RPMLift with pow() every step, 7.5 % of a step's
         instructions (callgrind, quad_x climbing). -->
    <force name="rotor-1" frame="BODY">
      <function name="rotors/rotor-1/thrust-lbs">
        <product>
          <value>2.4605163190276515e-08</value> <!-- mass-lift-kg * 2.204622621848776 / rpm-lift^2 -->
          <property>rotors/rotor-1/rpm</property>
          <property>rotors/rotor-1/rpm</property>
        </product>
      </function>
      <location unit="M"><x>-0.15909902576697318</x><y>0.15909902576697318</y><z>0.0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor-2" frame="BODY">
      <function name="rotors/rotor-2/thrust-lbs">
        <product>
          <value>2.4605163190276515e-08</value> <!-- mass-lift-kg * 2.204622621848776 / rpm-lift^2 -->
          <property>rotors/rotor-2/rpm</property>
          <property>rotors/rotor-2/rpm</property>
        </product>
      </function>
      <location unit="M"><x>0.15909902576697318</x><y>-0.15909902576697318</y><z>0.0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor-3" frame="BODY">
      <function name="rotors/rotor-3/thrust-lbs">
        <product>
          <value>2.4605163190276515e-08</value> <!-- mass-lift-kg * 2.204622621848776 / rpm-lift^2 -->
          <property>rotors/rotor-3/rpm</property>
          <property>rotors/rotor-3/rpm</property>
        </product>
      </function>
      <location unit="M"><x>-0.15909902576697318</x><y>-0.15909902576697318</y><z>0.0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <force name="rotor-4" frame="BODY">
      <function name="rotors/rotor-4/thrust-lbs">
        <product>
          <value>2.4605163190276515e-08</value> <!-- mass-lift-kg * 2.204622621848776 / rpm-lift^2 -->
          <property>rotors/rotor-4/rpm</property>
          <property>rotors/rotor-4/rpm</property>
        </product>
      </function>
      <location unit="M"><x>0.15909902576697318</x><y>0.15909902576697318</y><z>0.0</z></location>
      <direction><x>0</x><y>0</y><z>-1</z></direction>
    </force>
    <moment name="rotors-yaw" frame="BODY">
      <function name="rotors/yaw-torque-lbsft">
        <sum>
          <product>
            <value>1.2700368641891691e-09</value> <!-- -0.7375621492772656 * spin * torque-lift-nm / rpm-lift^2 -->
            <property>rotors/rotor-1/rpm</property>
            <property>rotors/rotor-1/rpm</property>
          </product>
          <product>
            <value>1.2700368641891691e-09</value> <!-- -0.7375621492772656 * spin * torque-lift-nm / rpm-lift^2 -->
            <property>rotors/rotor-2/rpm</property>
            <property>rotors/rotor-2/rpm</property>
          </product>
          <product>
            <value>-1.2700368641891691e-09</value> <!-- -0.7375621492772656 * spin * torque-lift-nm / rpm-lift^2 -->
            <property>rotors/rotor-3/rpm</property>
            <property>rotors/rotor-3/rpm</property>
          </product>
          <product>
            <value>-1.2700368641891691e-09</value> <!-- -0.7375621492772656 * spin * torque-lift-nm / rpm-lift^2 -->
            <property>rotors/rotor-4/rpm</property>
            <property>rotors/rotor-4/rpm</property>
          </product>
        </sum>
      </function>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </moment>
    <!-- Disturbances (a push, a kick, a tether): a force at the CG in local NED, zero unless a scenario sets one.
         mavfleet.sitl sets its magnitude to 1 and writes the force (lbf) as its direction, x, y, z: one force for
         the three axes (three forces of their own cost 3.5 % of a physics step's instructions, though zero). -->
    <force name="disturbance" frame="LOCAL">
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </force>
    <!-- Contacts with the world's actors and other vehicles (mavfleet.sitl.world): their force at the CG
         rides on the disturbance force above; their moment about the CG is this one, body axes, zero unless
         something touches the vehicle: mavfleet.sitl sets its magnitude to 1 and writes the moment (lbf ft) as
         its direction, l, m, n, every physics step of a contact. -->
    <moment name="contact" frame="BODY">
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </moment>
  </external_reactions>

  <aerodynamics>
    <axis name="X">
      <!-- linear (rotor) drag 0.25 N/(m/s) and quadratic body drag, Cd*A = 0.02 m^2 -->
      <function name="aero/force/x-linear-lbs">
        <product><value>-0.0171304</value><property>velocities/u-aero-fps</property></product>
      </function>
      <function name="aero/force/x-quadratic-lbs">
        <product>
          <value>-0.107639</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <property>velocities/u-aero-fps</property>
          <abs><property>velocities/u-aero-fps</property></abs>
        </product>
      </function>
    </axis>
    <axis name="Y">
      <!-- linear (rotor) drag 0.25 N/(m/s) and quadratic body drag, Cd*A = 0.02 m^2 -->
      <function name="aero/force/y-linear-lbs">
        <product><value>-0.0171304</value><property>velocities/v-aero-fps</property></product>
      </function>
      <function name="aero/force/y-quadratic-lbs">
        <product>
          <value>-0.107639</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <property>velocities/v-aero-fps</property>
          <abs><property>velocities/v-aero-fps</property></abs>
        </product>
      </function>
    </axis>
    <axis name="Z">
      <!-- linear (rotor) drag 0.3 N/(m/s) and quadratic body drag, Cd*A = 0.04 m^2 -->
      <function name="aero/force/z-linear-lbs">
        <product><value>-0.0205565</value><property>velocities/w-aero-fps</property></product>
      </function>
      <function name="aero/force/z-quadratic-lbs">
        <product>
          <value>-0.215278</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <property>velocities/w-aero-fps</property>
          <abs><property>velocities/w-aero-fps</property></abs>
        </product>
      </function>
    </axis>
    <axis name="ROLL">
      <!-- rotational air damping 0.002 N m/(rad/s) -->
      <function name="aero/moment/roll-damping-lbsft">
        <product><value>-0.00147512</value><property>velocities/p-aero-rad_sec</property></product>
      </function>
    </axis>
    <axis name="PITCH">
      <!-- rotational air damping 0.002 N m/(rad/s) -->
      <function name="aero/moment/pitch-damping-lbsft">
        <product><value>-0.00147512</value><property>velocities/q-aero-rad_sec</property></product>
      </function>
    </axis>
    <axis name="YAW">
      <!-- rotational air damping 0.002 N m/(rad/s) -->
      <function name="aero/moment/yaw-damping-lbsft">
        <product><value>-0.00147512</value><property>velocities/r-aero-rad_sec</property></product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
