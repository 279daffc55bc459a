<mujoco model="five_bar">
  <!-- the FIVE-BAR as a MuJoCo user might write it: degrees, a base body, joint positions -->
  <compiler angle="degree"/>
  <option gravity="0 0 -9.81" timestep="0.0001"/>
  <default>
    <joint limited="false" damping="0"/>
    <geom type="capsule" size="0.01" contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1" pos="0 0 -1"/>
    <body name="frame" euler="0 0 90">
      <body name="upper1" pos="-0.1 0 0">
        <joint name="th_a1" type="hinge" axis="0 0 1" armature="2e-4"/>
        <inertial pos="0.125 0 0" mass="1.0" diaginertia="1e-12 5.208333333333333e-3 5.208333333333333e-3"/>
        <geom fromto="0 0 0 0.25 0 0"/>
        <body name="housing1" pos="0.25 0 0" axisangle="0 0 1 0">
          <joint name="e1" type="slide" axis="1 0 0" stiffness="5.464e6" damping="40"/>
          <inertial pos="0 0 0" mass="0.2" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="fore1" pos="0.1 0 0">
            <joint name="th_p1" type="hinge" pos="-0.1 0 0" axis="0 0 1"/>
            <inertial pos="0.05 0 0" mass="0.5" fullinertia="1e-12 3.75e-3 3.75e-3 0 0 0"/>
            <geom fromto="-0.1 0 0 0.2 0 0"/>
            <body name="tool" pos="0.2 0 0">
              <inertial pos="0 0 0" mass="0.3" diaginertia="0 0 0"/>
            </body>
            <site name="left_tip" pos="0.2 0 0"/>
          </body>
        </body>
      </body>
      <body name="upper2" pos="0.1 0 0" quat="1 0 0 0">
        <joint name="th_a2" axis="0 0 2" armature="2e-4"/>
        <inertial pos="0.125 0 0" mass="1.0" diaginertia="1e-12 5.208333333333333e-3 5.208333333333333e-3"/>
        <body name="housing2" pos="0.25 0 0">
          <joint name="e2" type="slide" axis="1 0 0" stiffness="5.464e6" damping="40"/>
          <inertial pos="0 0 0" mass="0.2" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="fore2" euler="0 0 0">
            <joint name="th_p2" type="hinge" axis="0 0 1"/>
            <inertial pos="0.15 0 0" mass="0.5" diaginertia="1e-12 3.75e-3 3.75e-3"/>
            <site name="right_tip" pos="0.3 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <connect name="closure" site1="left_tip" site2="right_tip"/>
  </equality>
  <actuator>
    <motor name="m1" joint="th_a1" ctrlrange="-5 5"/>
    <general name="m2" joint="th_a2" gainprm="1"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="2.101853128183469 0.0 -1.4397549449782776 0.9770905214290049 0.0 1.4666079310536002"/>
  </keyframe>
</mujoco>
