# Parameters of calibration_node (SI units: m, s, rad, A). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
calibration_node:
  ros__parameters:
    # the stages' play (the robot's datasheet; here the simulated robot's default backlash)
    backlash: [2.0e-6, 2.0e-6, 2.0e-6, 0.0, 0.0, 0.0]
