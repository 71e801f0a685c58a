name: arm1-obstacle
description: arm1 beside a fixture - a post of 2.5 cm radius at (0.03, 0.08) m that the links and fingertip collide with, in the path of the elbow-minus reaches to the left front goals (DARC's obstacle setting)
link_lengths: [0.1, 0.1]
fingertip_offset: 0.01
link_radius: 0.01
density: 1000.0
armature: 0.002
damping: 0.005
gear: 0.5
joint_range: [-3.0, 3.0]
timestep: 0.01
frame_skip: 2
integrator: RK4
obstacle: [0.03, 0.08, 0.025]
