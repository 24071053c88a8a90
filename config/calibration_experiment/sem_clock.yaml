# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/sem_clock.yaml for sem_clock, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    publish_rate: 50.0            # /clock per wall second (every node handles each one)
