name: reacher-v5
description: Gymnasium's Reacher-v5 arm exactly (armature 1 dwarfs link inertia, so density barely matters)
link_lengths: [0.1, 0.1]
fingertip_offset: 0.01
link_radius: 0.01
density: 1000.0
armature: 1.0
damping: 1.0
gear: 200.0
joint_range: [-3.0, 3.0]
timestep: 0.01
frame_skip: 2
integrator: RK4
