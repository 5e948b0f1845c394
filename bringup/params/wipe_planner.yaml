# Parameters of wipe_planner.node (ROS 2 parameter file). `ros2 param list /wipe_planner`;
# each parameter's description: `ros2 param describe /wipe_planner <name>`.
/**:
  ros__parameters:
    use_sim_time: true
    policy_dir: ""            # "" = the shipped wipe_planner/policies/<task>.safetensors
    inflate_px: 2             # paper §VI: the policy sees the detected dirt inflated by 2 px
    wiper_size: [0.05, 0.30]  # pad along / across the wipe (m), for /planner/markers and scored_as_executed
    scored_as_executed: [spills]  # spills' candidates scored where the optimizer puts the pad (onto the table)
    frame_id: table
    stall_tolerance: 0.05     # the stall rule counts a mask with at most 5 % of its dirty pixels changed as unchanged
    bin_target: [0.22, 1.0]   # the bin of the default scene stands beside the +y edge
