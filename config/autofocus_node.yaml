# Parameters of autofocus_node (SI units: m, s). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
    method: model
    sharpness: normalized_variance
    roi: [0, 0, 0, 0]
    wd_min: 3.0e-3
    wd_max: 5.0e-2
    max_wd_step: 2.0e-3
    timeout: 120.0                # s of ROS time from the call
    max_frames: 2500              # every frame that arrives during a job counts
    wd_tolerance: 1.0e-6          # a WD within this of the command, on a frame scanned after
                                  # it, counts as at the command (the instrument's rounding)
    command_patience: 3           # frames after a command showing another WD …
    command_patience_s: 0.5       # … and that old: the instrument did not apply it, failed
    use_focus_steps: false        # steps only where the instrument maps them as ours does
    approach_margin: 2.0e-5
    servo_alpha: 20.0
    servo_threshold: -0.01
    servo_reversal_gain: 0.5      # α halves at each reversal (1: the paper's law unchanged)
    execution_gain: 5.0
    adam_alpha: 1.0e-5
    adam_beta1: 0.6
    adam_beta2: 0.6
    adam_delta: 1.0e-5
    search_steps: [100, 20, 1]
    search_half_range: 500
