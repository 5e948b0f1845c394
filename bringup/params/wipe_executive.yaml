# Parameters of wipe_planner.executive (ROS 2 parameter file). `ros2 param list /wipe_executive`.
/**:
  ros__parameters:
    default_task: crumbs
    max_wipes: 20
    force_setpoint: 10.0
    settle_time: 1.0
    crumbs_done_error: 0.02
    clean_tolerance_px: 0
    push_to_bin: true
    pile_spread: 0.15  # m²: crumbs at the bin spread more than this about their centroid are gathered again
    gather_spread: 0.025  # m²: crumbs closer together than this go to the bin wherever they lie
    gather_stall: 4  # observations without a 5 % better eq. (2) error before the crumbs go to the bin as they lie
    bin_progress: 0.7  # the pushes left this fraction of the dirty pixels: the rest go to the bin as they lie
    shorten_on_failure: [0.6, 0.35]
    clear_map_on_start: true  # each goal starts by calling /perception/clear_map
    max_failed_wipes: 3  # wipes in a row that may fail (optimizer refusal, controller stop) before the goal aborts
    replans: 1  # a wipe the optimizer refuses at every length: the planner proposes another (refused ones avoided)
    fallback_heuristic: true  # a wipe the optimizer refuses at every length is replaced by the greedy heuristic's
    unchanged_px: 2  # a finished wipe that changed at most this many mask pixels is not executed again on that mask
    idle_gain: 0.05  # ... or that lowered eq. (2) (crumbs) or the dirty pixels (spills) by less than 5 %
    same_wipe_tolerance: 0.03  # m: wipes whose starts and ends lie this close are the same
