# Parameters of target_trajectory (pixels, seconds). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
    shape: circle
    centre: [319.5, 239.5]
    size: 100.0
    period: 10.0
    rate: 33.0
