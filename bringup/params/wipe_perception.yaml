# Parameters of wipe_perception.node (ROS 2 parameter file). `ros2 param list /wipe_perception`;
# each parameter's description: `ros2 param describe /wipe_perception <name>`.
/**:
  ros__parameters:
    task: all
    crumbs_hsv: [15.0, 150.0, 60.0, 32.0, 255.0, 255.0]
    spills_hsv: [135.0, 150.0, 50.0, 160.0, 255.0, 255.0]
    inflate_px: 0  # the mask is the detected dirt; the planner inflates it for the policy (paper §VI)
    max_dirt_height: 0.03
    min_table_in_view: 0.9
    memory: true  # cells out of view keep their last observation; /perception/clear_map forgets (false: one frame each)
    obstacle_memory: true  # obstacle points stay until a later ray passes through them (false: each sweep alone)
    obstacle_rate: 2.0  # Hz: boxes fitted and published (every sweep updates the memory)
    table_pose: [0.6, -0.5, 0.75, 0.0]
    table_size: [1.0, 1.0]
    sync_tolerance: 0.05
    odom_tolerance: 0.2
    log_throttle: 5.0
    camera_depth_stride: 4
    camera_depth_max_age: 1.0
    floor_height: 0.03
    voxel: 0.02
    cluster_tolerance: 0.08
    merge_distance: 0.5
    merge_max_extent: 0.6
    min_cluster_points: 5
    robot_box: [-0.35, 0.35, -0.3, 0.3]
    robot_height: 2.0
    self_filter_radius: 0.18
    table_margin: 0.01
    table_edge_band: 0.06
    table_yaw_tolerance: 0.05
    chair_extent: [0.38, 0.6]
    bin_top: [0.5, 0.66]
    chair_size: [0.42, 0.42]
    chair_height: 0.91
    min_obstacle_depth: 0.3  # m: a bin seen as its near wall is taken to be this deep behind it
