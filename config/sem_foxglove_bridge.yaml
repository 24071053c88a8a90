# Parameters of sem_foxglove_bridge (SI units). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
    host: 127.0.0.1               # localhost only; Foxglove: ws://127.0.0.1:8765
    port: 8765
    max_fps: 10.0
    max_side: 1024
    jpeg_quality: 85
    model_file: config/robot_nominal.yaml
