name: human
description: A differently scaled, thicker arm (flesh-like density, more damping) that simulates human demonstrations
link_lengths: [0.12, 0.1]
fingertip_offset: 0.015
link_radius: 0.015
density: 1060.0
armature: 0.003
damping: 0.01
gear: 0.6
joint_range: [-2.6, 2.6]
timestep: 0.01
frame_skip: 2
integrator: RK4
