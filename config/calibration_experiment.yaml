# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from each node's defaults (config/<node>.yaml), loaded after them. SI units (m, s, rad).
/**:
  ros__parameters:
    use_sim_time: true
sem_clock:
  ros__parameters:
    publish_rate: 50.0            # /clock per wall second (every node handles each one)
robot_driver_node:
  ros__parameters:
    publish_rate: 20.0            # joint_states per (simulated) second
    command_timeout: 1.0          # frames are 0.5 s apart: the servo commands at 10 Hz
sem_camera_node:
  ros__parameters:
    scene: sphere
    magnification: 4000.0         # 0.28 µm pixels, 72 µm field: the paper's 60 µm field
    width: 256
    height: 256
    dwell_time: 7.5e-6            # 0.5 s frames (the paper: 1 Hz)
autofocus_node:
  ros__parameters:
    method: model
    track_alpha: 0.1              # tracking steps of 0.1 DOF: the object is nearly still
visual_servo_node:
  ros__parameters:
    feature_radius: 30.0          # the sphere (17 px radius) and the start of its beam
    rate: 10.0
    gain: 0.5                     # 0.25 of the error per frame, one frame late
    depth_gain: 0.2               # depth from focus is noisy: a slower depth axis
    stale_periods: 4.0            # frames late by wall delays × the real-time factor
calibration_node:
  ros__parameters:
    max_leg: 0.0131               # 0.75° legs with the nominal model (~20 µm off each) …
    max_leg_refined: 0.0524       # … 3° once its tool is fitted
    refine_after: 3
    leg_speed: 0.0044             # 0.25 °/s: a few pixels of motion per frame
    recentre_px: 10.0             # between legs the object only has to stay well in view
    converge_px: 1.0
    depth_tolerance: 1.0e-4       # the depth residual is measured and removed, not waited out
    average_frames: 20            # 10 s: the window of autofocus/depth_fit (10 samples, one
                                  # every other frame), whose last value is recorded
    configuration_timeout: 180.0
    validate_period: 120.0        # s: the sinusoids at half the default speeds (the robot's
                                  # following error adds to the model's at 60 s)
