<?xml version="1.0"?>
<!-- The closed loop of the three nodes, as `auv_loop` starts it (README, "One command:
     auv_loop"); after `colcon build` and sourcing the install:

       ros2 launch auv_diving_control auv_loop.launch.xml
       ros2 launch auv_diving_control auv_loop.launch.xml lockstep:=true namespace:=/auv1 \
           controller:=cascade observer:=kalman profile:=remus_thesis duration:=60.0

     Each node gets its params file from share/auv_diving_control/config (every parameter at
     its default), then the arguments; lockstep:=true sets what config/lockstep.yaml sets
     (the sim's lockstep, the others' use_sim_time). observer:=none starts no observer and
     remaps the controller's state_estimate to ground_truth (state feedback). The defaults
     below are the params files' (tests/test_loop_cli.py checks the file against the nodes'
     declared parameters, setup.py's executables and config/). -->
<launch>
  <arg name="namespace" default="" description="namespace of the three nodes, e.g. /auv1"/>
  <arg name="profile" default="remus_thesis"
       description="vehicle_profile of every node: a name in config/vehicles or a YAML path"/>
  <arg name="controller" default="lqr" description="the controller's control law"/>
  <arg name="observer" default="kalman"
       description="the observer; none: state feedback on ground_truth, no observer node"/>
  <arg name="lockstep" default="false"
       description="true: lockstep on the sim's /clock; false: real time"/>
  <arg name="duration" default="0.0"
       description="the sim's end_time (s of vehicle time; 0: never)"/>
  <let name="config" value="$(find-pkg-share auv_diving_control)/config"/>

  <node pkg="auv_diving_control" exec="auv_sim_node" name="auv_sim"
        namespace="$(var namespace)" output="screen">
    <param from="$(var config)/auv_sim.yaml"/>
    <param name="vehicle_profile" value="$(var profile)"/>
    <param name="lockstep" value="$(var lockstep)"/>
    <param name="end_time" value="$(var duration)"/>
  </node>

  <node pkg="auv_diving_control" exec="auv_observer_node" name="auv_observer"
        namespace="$(var namespace)" output="screen"
        unless="$(equals $(var observer) none)">
    <param from="$(var config)/auv_observer.yaml"/>
    <param name="vehicle_profile" value="$(var profile)"/>
    <param name="observer" value="$(var observer)"/>
    <param name="use_sim_time" value="$(var lockstep)"/>
  </node>

  <node pkg="auv_diving_control" exec="auv_controller_node" name="auv_controller"
        namespace="$(var namespace)" output="screen"
        unless="$(equals $(var observer) none)">
    <param from="$(var config)/auv_controller.yaml"/>
    <param name="vehicle_profile" value="$(var profile)"/>
    <param name="controller" value="$(var controller)"/>
    <param name="use_sim_time" value="$(var lockstep)"/>
  </node>

  <!-- observer:=none: the controller on the true state (auv_loop's remap, auv_tools.run) -->
  <node pkg="auv_diving_control" exec="auv_controller_node" name="auv_controller"
        namespace="$(var namespace)" output="screen"
        if="$(equals $(var observer) none)">
    <param from="$(var config)/auv_controller.yaml"/>
    <param name="vehicle_profile" value="$(var profile)"/>
    <param name="controller" value="$(var controller)"/>
    <param name="use_sim_time" value="$(var lockstep)"/>
    <remap from="state_estimate" to="ground_truth"/>
  </node>
</launch>
