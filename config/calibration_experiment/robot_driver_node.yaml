# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/robot_driver_node.yaml for robot_driver_node, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    publish_rate: 10.0            # joint_states per (simulated) second: 5 a frame (the servo
                                  # interpolates them at each frame's time); at real-time
                                  # factor 10 the graph took 1.59 cores with 20, 1.38 with 10
    command_timeout: 1.0          # frames are 0.5 s apart: the servo commands at 10 Hz
