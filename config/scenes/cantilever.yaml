# (d) A gold-coated tip-less cantilever held by the robot above a silicon micro-part of
# 500 × 10 × 20 µm³ (the autofocus paper's depth-control test at ×8300, Fig. 5 and 7). The
# cantilever's free end is 2 µm beyond the TCP; it starts 120 µm above the micro-part's top face.
name: cantilever
description: tip-less cantilever (robot) above a 500×10×20 µm³ silicon micro-part
reference: tcp
default_tcp_pose: {xyz: [6.0e-6, -8.0e-6, 9.47e-3], rpy: [0.0, -1.5707963267948966, 3.141592653589793]}
objects:
  - name: cantilever
    shape: box
    attach: tcp
    size: [2.0e-6, 20.0e-6, 300.0e-6]
    pose: {xyz: [0.0, 0.0, -148.0e-6]}
    material: gold
    texture: {period: 50.0e-6, amplitude: 0.35, seed: 41}
  - name: micro_part
    shape: box
    attach: sem
    size: [500.0e-6, 10.0e-6, 20.0e-6]
    pose: {xyz: [0.0, 10.0e-6, 9.61e-3]}
    material: silicon
    texture: {period: 50.0e-6, amplitude: 0.3, seed: 42}
  - name: substrate
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 9.62e-3]}
    material: silicon
    texture: {period: 50.0e-6, amplitude: 0.3, seed: 43}
