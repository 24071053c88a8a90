# A textured 400 µm silicon cube with a gold marker, held by the robot, for the optical
# microscopes of the IBVS and stereo papers (a micro-part on the gripper). Its centre is
# the TCP. Seen from camera 1 (along the world z) its top face; from a second camera along
# the world x, a side face.
name: microcube
description: textured 400 µm cube with a gold marker, held by the robot (optical microscope)
reference: tcp
default_tcp_pose: {xyz: [0.0, 0.0, 0.05], rpy: [0.0, -1.5707963267948966, 3.141592653589793]}
objects:
  - name: cube
    shape: box
    attach: tcp
    size: [400.0e-6, 400.0e-6, 400.0e-6]
    material: silicon
    texture: {period: 2.0e-3, amplitude: 0.8, seed: 71}
  - name: marker
    shape: box
    attach: tcp
    size: [10.0e-6, 120.0e-6, 120.0e-6]
    pose: {xyz: [-204.0e-6, 80.0e-6, 80.0e-6]}
    material: gold
    texture: {period: 1.0e-3, amplitude: 0.4, seed: 72}
  - name: table
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 0.055]}
    material: carbon
    texture: {period: 20.0e-3, amplitude: 0.6, seed: 73}
