name: arm1
description: The paper's first arm - light and short; low armature so link inertia shapes the dynamics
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
