# Parameters of depth_control (SI units: m, s). Loaded by scripts/run_node.sh. The autofocus
# paper's depth control: reference_depth and dof are set by whoever asks for an approach.
/**:
  ros__parameters:
    use_sim_time: false
    reference_depth: 0.0          # not set: approach refused
    dof: 0.0
    gain: 0.5                     # 1/s of what is left to the near edge of the reference's DOF
    max_speed: 5.0e-6             # first pass; the later ones at a fifth of it
    tolerance: 1.0e-6
    settle_fits: 8
    stale: 1.5
    silence: 30.0
    timeout: 1800.0
    model_file: config/robot_nominal.yaml
    rate: 10.0
