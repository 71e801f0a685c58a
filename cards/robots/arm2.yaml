name: arm2
description: The paper's second arm - a longer upper link, a shorter forearm and 4x the density of arm1
link_lengths: [0.15, 0.09]
fingertip_offset: 0.01
link_radius: 0.01
density: 4000.0
armature: 0.002
damping: 0.005
gear: 0.5
joint_range: [-3.0, 3.0]
timestep: 0.01
frame_skip: 2
integrator: RK4
