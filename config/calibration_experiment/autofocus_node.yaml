# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/autofocus_node.yaml for autofocus_node, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    method: model
    track_alpha: 0.1              # tracking steps of 0.1 DOF: the object is nearly still
