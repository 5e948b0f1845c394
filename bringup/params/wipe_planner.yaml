# Parameters of `python -m wipe_planner.node` that differ from its defaults (PlannerSettings in
# wipe_planner/node.py; `python -m wipe_ros.params wipe_planner.node` lists them all).
/**:
  ros__parameters:
    use_sim_time: true
