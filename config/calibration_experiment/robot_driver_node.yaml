# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/robot_driver_node.yaml for robot_driver_node, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    publish_rate: 20.0            # joint_states per (simulated) second (10 saved CPU at factor
                                  # 10, 1.38 cores against 1.59, but two runs at 4 validated
                                  # at 1.07 and 1.60 µm, their models alone 0.54 and 0.84 µm)
    command_timeout: 1.0          # frames are 0.5 s apart: the servo commands at 10 Hz
