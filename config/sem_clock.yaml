# Parameters of sem_clock, the simulation's /clock (SI units). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    real_time_factor: 1.0
    publish_rate: 200.0
