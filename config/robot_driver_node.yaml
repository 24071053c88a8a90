# Parameters of robot_driver_node (SI units: m, rad, s). Loaded by scripts/run_node.sh.
# j1-j3: x, y, z linear stages; j4, j5: goniometer; j6: rotation stage (no stroke).
/**:
  ros__parameters:
    use_sim_time: false
    backend: sim
    position_min: [-6.0e-3, -6.0e-3, -6.0e-3, -0.17453292519943295, -0.17453292519943295, -3.141592653589793]
    position_max: [6.0e-3, 6.0e-3, 6.0e-3, 0.17453292519943295, 0.17453292519943295, 3.141592653589793]
    continuous: [false, false, false, false, false, true]
    max_velocity: [1.0e-3, 1.0e-3, 1.0e-3, 0.05, 0.05, 0.5]
    max_acceleration: [5.0e-2, 5.0e-2, 5.0e-2, 2.0, 2.0, 10.0]
    time_constant: 5.0e-3
    encoder_resolution: [1.0e-9, 1.0e-9, 1.0e-9, 1.0e-6, 1.0e-6, 1.0e-6]
    encoder_noise: [1.0e-9, 1.0e-9, 1.0e-9, 1.0e-6, 1.0e-6, 1.0e-6]
    initial_positions: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    command_timeout: 0.1           # velocity watchdog [s]: the servo sends at 20 Hz
    publish_rate: 200.0           # joint_states [Hz of ROS time]
    control_rate: 200.0           # commands and trajectories sampled into the axes [Hz]
