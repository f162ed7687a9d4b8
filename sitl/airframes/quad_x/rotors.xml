<?xml version="1.0"?>
<!--
  Rotor table of the quad_x airframe, read by JSBSim (which integrates the motor lag here; the
  rotor forces in quad_x.xml take their rpm) and by mavfleet's sitl.airframe (which reports it to
  the autopilot).
  - mass and inertia: JSBSim's F450 example airframe (1.4 kg, Ixx = Iyy = 0.019, Izz = 0.0252 kg m^2).
  - rotors: DJI E305 (2312E 960 KV, 9450 props) published figures: 400 g recommended lift per
    rotor, 850 g maximum; RPMLift 5600 rpm at 350 g and rpm-max 8700 rpm follow F = k rpm^2.
  - reaction torque: torque/thrust = 0.0157 m for a 9x4.5 in prop (UIUC propeller database,
    static CT 0.11, CP 0.045), so 0.054 N m at 3.43 N.
  - motor time constant 20 ms: between PX4 Gazebo iris timeConstantUp (12.5 ms) and Down (25 ms).
  - drag: linear rotor drag 0.25 N/(m/s) horizontally (order of the rotor-drag coefficients
    identified for 1-2 kg quadrotors), body Cd*A 0.02 m^2.
  Per rotor: mass-lift-kg (MassLift: mass one rotor lifts at RPMLift), rpm-lift (RPMLift),
  rpm-max (speed at full command), spin (+1 clockwise seen from above, -1 counter-clockwise),
  tau-s (first-order motor time constant on rotor speed), torque-lift-nm (reaction torque at
  RPMLift, so k_m = torque_lift / RPMLift^2), diameter-m (propeller diameter, for the power draw). cmd-norm is the command in [0, 1] (rpm = cmd * rpm-max),
  written by the simulation every control step. The rotor forces in the main file carry each rotor's k
  (mass-lift-kg, rpm-lift) and k_m (torque-lift-nm, spin, rpm-lift) as numbers: mavfleet.sitl.airframe refuses
  the airframe when they are not this table's, and names the numbers to write there after an edit here.
-->
<system name="rotors">
  <!-- flight battery: LiPo cells in series and capacity; drained by the rotors' electric power -->
  <property value="4">battery/cells</property>
  <property value="5000">battery/capacity-mah</property>
  <!-- rotor 1 -->
  <property value="0.35">rotors/rotor-1/mass-lift-kg</property>
  <property value="5600">rotors/rotor-1/rpm-lift</property>
  <property value="8700">rotors/rotor-1/rpm-max</property>
  <property value="-1">rotors/rotor-1/spin</property>
  <property value="0.02">rotors/rotor-1/tau-s</property>
  <property value="0.054">rotors/rotor-1/torque-lift-nm</property>
  <property value="0.239">rotors/rotor-1/diameter-m</property>
  <property value="0.0">rotors/rotor-1/cmd-norm</property>
  <!-- rotor 2 -->
  <property value="0.35">rotors/rotor-2/mass-lift-kg</property>
  <property value="5600">rotors/rotor-2/rpm-lift</property>
  <property value="8700">rotors/rotor-2/rpm-max</property>
  <property value="-1">rotors/rotor-2/spin</property>
  <property value="0.02">rotors/rotor-2/tau-s</property>
  <property value="0.054">rotors/rotor-2/torque-lift-nm</property>
  <property value="0.239">rotors/rotor-2/diameter-m</property>
  <property value="0.0">rotors/rotor-2/cmd-norm</property>
  <!-- rotor 3 -->
  <property value="0.35">rotors/rotor-3/mass-lift-kg</property>
  <property value="5600">rotors/rotor-3/rpm-lift</property>
  <property value="8700">rotors/rotor-3/rpm-max</property>
  <property value="1">rotors/rotor-3/spin</property>
  <property value="0.02">rotors/rotor-3/tau-s</property>
  <property value="0.054">rotors/rotor-3/torque-lift-nm</property>
  <property value="0.239">rotors/rotor-3/diameter-m</property>
  <property value="0.0">rotors/rotor-3/cmd-norm</property>
  <!-- rotor 4 -->
  <property value="0.35">rotors/rotor-4/mass-lift-kg</property>
  <property value="5600">rotors/rotor-4/rpm-lift</property>
  <property value="8700">rotors/rotor-4/rpm-max</property>
  <property value="1">rotors/rotor-4/spin</property>
  <property value="0.02">rotors/rotor-4/tau-s</property>
  <property value="0.054">rotors/rotor-4/torque-lift-nm</property>
  <property value="0.239">rotors/rotor-4/diameter-m</property>
  <property value="0.0">rotors/rotor-4/cmd-norm</property>

  <channel name="rotor speed">
    <!-- Each lag filter's c1 is 1 / tau-s (0.02 s), written as a number: given as a property, JSBSim would
         compute the filter's coefficients again every step, and with the four functions for 1 / tau-s a physics
         step cost 5 % more, 0.2-0.3 us (sitl.airframe checks that c1 is 1 / tau-s). -->
    <fcs_function name="rotors/rotor-1/rpm-cmd">
      <function><product>
        <property>rotors/rotor-1/cmd-norm</property>
        <property>rotors/rotor-1/rpm-max</property>
      </product></function>
      <clipto><min>0</min><max>rotors/rotor-1/rpm-max</max></clipto>
    </fcs_function>
    <lag_filter name="rotors/rotor-1/rpm">
      <input>rotors/rotor-1/rpm-cmd</input>
      <c1>50.0</c1> <!-- 1 / tau-s -->
    </lag_filter>
    <fcs_function name="rotors/rotor-2/rpm-cmd">
      <function><product>
        <property>rotors/rotor-2/cmd-norm</property>
        <property>rotors/rotor-2/rpm-max</property>
      </product></function>
      <clipto><min>0</min><max>rotors/rotor-2/rpm-max</max></clipto>
    </fcs_function>
    <lag_filter name="rotors/rotor-2/rpm">
      <input>rotors/rotor-2/rpm-cmd</input>
      <c1>50.0</c1> <!-- 1 / tau-s -->
    </lag_filter>
    <fcs_function name="rotors/rotor-3/rpm-cmd">
      <function><product>
        <property>rotors/rotor-3/cmd-norm</property>
        <property>rotors/rotor-3/rpm-max</property>
      </product></function>
      <clipto><min>0</min><max>rotors/rotor-3/rpm-max</max></clipto>
    </fcs_function>
    <lag_filter name="rotors/rotor-3/rpm">
      <input>rotors/rotor-3/rpm-cmd</input>
      <c1>50.0</c1> <!-- 1 / tau-s -->
    </lag_filter>
    <fcs_function name="rotors/rotor-4/rpm-cmd">
      <function><product>
        <property>rotors/rotor-4/cmd-norm</property>
        <property>rotors/rotor-4/rpm-max</property>
      </product></function>
      <clipto><min>0</min><max>rotors/rotor-4/rpm-max</max></clipto>
    </fcs_function>
    <lag_filter name="rotors/rotor-4/rpm">
      <input>rotors/rotor-4/rpm-cmd</input>
      <c1>50.0</c1> <!-- 1 / tau-s -->
    </lag_filter>
  </channel>
</system>
