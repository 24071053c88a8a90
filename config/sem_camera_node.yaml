# Parameters of sem_camera_node (SI units: m, s, rad, A). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
