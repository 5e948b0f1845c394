# Parameters of wipe_planner.node (ROS 2 parameter file). `ros2 param list /wipe_planner`;
# each parameter's description: `ros2 param describe /wipe_planner <name>`.
/**:
  ros__parameters:
    use_sim_time: true
    policy_dir: ""            # "" = the shipped wipe_planner/policies/<task>.safetensors
    # Paper §VI inflates the perceived mask by 2 px once. In this graph wipe_perception already
    # does it (its inflate_px: 2), so the planner adds none; the node's own default (2) is for
    # masks that come straight from a sensor or `ros2 service call`.
    inflate_px: 0
    wiper_size: [0.05, 0.30]  # pad along / across the wipe (m), for /planner/markers
    frame_id: table
    stall_tolerance: 0.05     # the stall rule counts a mask with at most 5 % of its dirty pixels changed as unchanged
    bin_target: [0.22, 1.0]   # the bin of the default scene stands beside the +y edge
