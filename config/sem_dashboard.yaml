# Parameters of sem_dashboard, the lab page (SI units). Loaded by scripts/run_node.sh.
/**:
  ros__parameters:
    use_sim_time: false
    host: 127.0.0.1               # localhost only; the page is http://127.0.0.1:8080/
    port: 8080
    max_fps: 10.0                 # frames sent to each page per second at most
    max_side: 512                 # frames downscaled to this longer side [px]
    jpeg_quality: 85
    frames: auto                  # sem/preview while a camera offers it, else sem/image
