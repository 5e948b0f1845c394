# Parameters of `python -m wipe_trajopt.node` (see PARAMETERS in wipe_trajopt/node.py).
/**:
  ros__parameters:
    use_sim_time: true
    table_pose: [0.6, -0.5, 0.75, 0.0]
    table_size: [1.0, 1.0]
    wipe_speed: 0.15
    hover: 0.05
    drive_speed_fraction: 0.9  # the drive before the wipe, of the base's URDF limits (0.5 m/s, 1 rad/s)
    urdf_path: ""
    obstacle_margin: 0.05  # perceived obstacles but the table grow by this on every side (m)
    workspace_radius: 10.0  # m: a start state whose base lies farther from the table is refused
    plan_time_budget: 30.0  # wall s one plan may take; past it: success=false
    plan_iteration_budget: 1500  # solver iterations one plan may take
    max_state_age: 0.5  # s: a request without start_state is refused when /joint_states is older
    max_obstacle_age: 3.0  # s: a request without obstacles is refused when /perception/obstacles is older
    require_obstacles: true  # a request without obstacles is refused until /perception/obstacles arrives
