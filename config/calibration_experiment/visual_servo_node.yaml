# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/visual_servo_node.yaml for visual_servo_node, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    feature_radius: 30.0          # the sphere (17 px radius) and the start of its beam
    rate: 10.0
    gain: 0.5                     # 0.25 of the error per frame, one frame late
    depth_gain: 0.2               # depth from focus is noisy: a slower depth axis
    stale_periods: 4.0            # frames late by wall delays × the real-time factor
    feed_forward: false           # the servo never runs while the revolute joints turn here; a
                                  # frame's state from the end of a 1 °/s leg fed 100 µm/s of
                                  # compensation into the first commands after it (object lost)
    min_inliers: 8                # the sphere's region holds ~20 tracked features; a leg whose
                                  # first frame moved the object 6 px (beyond the drift the last
                                  # legs predicted) kept 11 inliers and was lost at 12 (2 of 7
                                  # fresh-clone main jobs, both at configuration 38 of 50)
