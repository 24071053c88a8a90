# Parameters of calibration_node (SI units: m, s, rad, A). Loaded by scripts/run_node.sh.
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: false
    # the stages' play (the robot's datasheet; here the simulated robot's default backlash)
    backlash: [2.0e-6, 2.0e-6, 2.0e-6, 0.0, 0.0, 0.0]
