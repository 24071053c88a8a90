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
    hold_depth: true              # the servo's depth axis held from convergence to the record:
    average_frames: 30            # 15 s of a still object, the last 10 s of them the window
                                  # of autofocus/depth_fit (20 samples), whose last value is
                                  # recorded; the fit needs ~5 s to settle once the object
                                  # stops (its error over 49 records 0.73 µm at 10 s, 0.61 at
                                  # 15 s, 0.58 at 20 s; a bag of the experiment)
    configuration_timeout: 180.0
    validate_period: 120.0        # s: the sinusoids at half the default speeds (the robot's
                                  # following error adds to the model's at 60 s)
