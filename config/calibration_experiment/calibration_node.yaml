# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/calibration_node.yaml for calibration_node, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    max_leg: 0.0131               # 0.75° legs with the nominal model (~20 µm off each) …
    max_leg_refined: 0.0524       # … 3° once its tool is fitted
    refine_after: 3
    leg_speed: 0.0044             # 0.25 °/s with the nominal model: ~12 px per frame …
    leg_speed_refined: 0.0349     # … up to 2 °/s once the model is refined, as fast as
    leg_drift: 2.0e-6             # keeps the drift measured over the last legs (per degree)
                                  # within 2 µm/s in the image (7 px/s, 3.5 px per frame)
    recentre_px: 10.0             # between legs the object only has to stay well in view
    converge_px: 1.0
    depth_tolerance: 1.0e-4       # the depth residual is measured and removed, not waited out
    average_frames: 20            # 10 s: the window of autofocus/depth_fit (10 samples, one
                                  # every other frame), whose last value is recorded
    configuration_timeout: 180.0
    validate_period: 120.0        # s: the sinusoids at half the default speeds (the robot's
                                  # following error adds to the model's at 60 s)
