# Parameters of sem_foxglove_bridge (SI units). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
    host: 127.0.0.1               # localhost only; Foxglove: ws://127.0.0.1:8765
    port: 8765
    max_fps: 10.0
    max_side: 1024
    jpeg_quality: 85
    frames: auto                  # sem/preview while a camera offers it, else sem/image
    joint_rate: 30.0              # /joint_states, /robot/tcp_pose bridged per second at most
    model_file: config/robot_nominal.yaml
