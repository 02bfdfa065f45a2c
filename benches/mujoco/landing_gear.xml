<!-- The landing gear of config/plant/thesis.toml in MuJoCo, for benches/run_plant.sh only (never a
     test): a 2.5 kg box (0.2 x 0.1 x 0.2 m), hips at (+-0.1, +-0.05, -0.1) m, per leg a hip and a
     knee about body x (servo angle 0 = link pointing down, hil/src/plant/kinematics.rs), links
     0.0935 m / 0.1 kg and 0.1045 m / 0.15 kg, armature 0.003 kg m^2, the servos as position
     actuators with the plant bench's hold law (50 N m/rad, 0.5 N m s/rad), soft point feet
     (solref -900 -25: stiffness and damping as in [foot_contact]), a 20 degree slope with its steepest
     ascent at azimuth 100 degrees, 1 ms step. 14 DoF, 4 contacts when standing. -->
<mujoco model="landing_gear">
  <compiler angle="radian"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <default>
    <joint axis="1 0 0" armature="0.003" limited="true" range="-2.618 2.618"/>
    <geom contype="0" conaffinity="0"/>
    <position kp="50" kv="0.5" ctrllimited="false"/>
  </default>
  <worldbody>
    <!-- normal (-sin20 cos100, -sin20 sin100, cos20) -->
    <geom name="slope" type="plane" size="5 5 0.1" zaxis="0.05939 -0.33682 0.93969"
          contype="1" conaffinity="1" friction="0.8 0.005 0.0001"/>
    <body name="body" pos="0 0 0.32">
      <freejoint/>
      <geom type="box" size="0.1 0.05 0.1" mass="2.5"/>
      <body name="lf_upper" pos="0.1 0.05 -0.1">
        <joint name="lf_hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.0935" size="0.015" mass="0.1"/>
        <body name="lf_lower" pos="0 0 -0.0935">
          <joint name="lf_knee"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.1045" size="0.015" mass="0.15"/>
          <geom name="lf_foot" type="sphere" pos="0 0 -0.1045" size="0.002" mass="0"
                contype="1" conaffinity="1" solref="-900 -25"/>
        </body>
      </body>
      <body name="rf_upper" pos="0.1 -0.05 -0.1">
        <joint name="rf_hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.0935" size="0.015" mass="0.1"/>
        <body name="rf_lower" pos="0 0 -0.0935">
          <joint name="rf_knee"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.1045" size="0.015" mass="0.15"/>
          <geom name="rf_foot" type="sphere" pos="0 0 -0.1045" size="0.002" mass="0"
                contype="1" conaffinity="1" solref="-900 -25"/>
        </body>
      </body>
      <body name="lb_upper" pos="-0.1 0.05 -0.1">
        <joint name="lb_hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.0935" size="0.015" mass="0.1"/>
        <body name="lb_lower" pos="0 0 -0.0935">
          <joint name="lb_knee"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.1045" size="0.015" mass="0.15"/>
          <geom name="lb_foot" type="sphere" pos="0 0 -0.1045" size="0.002" mass="0"
                contype="1" conaffinity="1" solref="-900 -25"/>
        </body>
      </body>
      <body name="rb_upper" pos="-0.1 -0.05 -0.1">
        <joint name="rb_hip"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.0935" size="0.015" mass="0.1"/>
        <body name="rb_lower" pos="0 0 -0.0935">
          <joint name="rb_knee"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.1045" size="0.015" mass="0.15"/>
          <geom name="rb_foot" type="sphere" pos="0 0 -0.1045" size="0.002" mass="0"
                contype="1" conaffinity="1" solref="-900 -25"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- Landing pose (servo angles, LF RF LB RB): hips +-pi/2, knees -+pi/2. -->
    <position joint="lf_hip"/>
    <position joint="lf_knee"/>
    <position joint="rf_hip"/>
    <position joint="rf_knee"/>
    <position joint="lb_hip"/>
    <position joint="lb_knee"/>
    <position joint="rb_hip"/>
    <position joint="rb_knee"/>
  </actuator>
</mujoco>
