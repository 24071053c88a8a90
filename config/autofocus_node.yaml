# Parameters of autofocus_node (SI units: m, s). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
    method: servo
    sharpness: normalized_variance
    roi: [0, 0, 0, 0]
    wd_min: 3.0e-3
    wd_max: 5.0e-2
    max_wd_step: 2.0e-3
    timeout: 120.0
    approach_margin: 2.0e-5
    servo_alpha: 20.0
    servo_threshold: -0.01
    execution_gain: 5.0
    adam_alpha: 1.0e-5
    adam_beta1: 0.6
    adam_beta2: 0.6
    adam_delta: 1.0e-5
    search_steps: [100, 20, 1]
    search_half_range: 500
