# Parameters of wipe_planner.node (ROS 2 parameter file). `ros2 param list /wipe_planner`.
/**:
  ros__parameters:
    use_sim_time: true
    policy_dir: ""            # "" = the shipped wipe_planner/policies/<task>.safetensors
    inflate_px: 2             # paper §VI: the perceived mask is inflated by 2 px before the policy
    wiper_size: [0.05, 0.30]  # pad along / across the wipe (m), for /planner/markers
    frame_id: table
