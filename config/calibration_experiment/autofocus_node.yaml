# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/autofocus_node.yaml for autofocus_node, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    method: pair                  # the global autofocus: 5 frames where model took 7-8, and
                                  # nearer best focus (+4.07 ± 0.29 µm against +7.99 ± 5.63 µm,
                                  # 24 runs each; benchmarks/autofocus.py --only calibration).
                                  # The records keep the tracking fit (±0.06 µm; pair ±4.67)
    track_alpha: 0.1              # tracking steps of 0.1 DOF: the object is nearly still
    track_dither: 0.5             # probes at ±0.5 DOF: the depth fit's static scatter 0.22 µm
                                  # against 0.51 µm at ±0.3 (ROS-free probe); in one experiment
                                  # run, model-only open loop 1.11 µm (1.13-1.71 at 0.3, 4 runs)
    track_fit_all_frames: true    # the depth fit also takes the frames Adam skips (one in two
    track_fit_samples: 20         # at 2 Hz): 20 samples, the same 10 s window
    track_fit_pull: 0.2           # the probes straddle the fitted peak, not Adam's wandering
                                  # ξ: the fit's scatter 0.07 µm against 1.01 µm without on
                                  # the layered defocus, 0.07 against 0.06 on the continuous
                                  # one (16 runs of the still sphere, ROS-free; 0.5 oscillates)
