# Parameters of calibration_node (SI units: m, s, rad, A). Loaded by scripts/run_node.sh.
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: false
