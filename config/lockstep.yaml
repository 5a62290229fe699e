# Lockstep for all three nodes: the sim publishes /clock and waits for each command; the
# observer and controller run on sim time and answer every sample at once.
#   auv_sim_node        --ros-args --params-file config/lockstep.yaml
#   auv_observer_node   --ros-args --params-file config/lockstep.yaml
#   auv_controller_node --ros-args --params-file config/lockstep.yaml
# Sections are `/**/<node>`: they apply under any namespace (`-r __ns:=/auv1`).
/**/auv_sim:
  ros__parameters:
    lockstep: true
/**/auv_observer:
  ros__parameters:
    use_sim_time: true
/**/auv_controller:
  ros__parameters:
    use_sim_time: true
