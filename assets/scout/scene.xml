<!-- Stand-alone scene for the Scout 2.0: flat ground, a light, the robot. -->
<mujoco model="scout_scene">
  <include file="robot.xml"/>

  <option timestep="0.002" integrator="implicitfast" cone="elliptic">
    <flag sleep="enable"/>
  </option>

  <visual>
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="6"/>
  </visual>

  <worldbody>
    <light name="sun" pos="0 0 10" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="20 20 0.1" group="0" rgba="0.45 0.38 0.28 1"
          friction="0.9 0.01 0.001" condim="3" contype="2" conaffinity="2"/>
  </worldbody>
</mujoco>
