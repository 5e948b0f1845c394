# Parameters of `python -m wipe_planner.executive` that differ from its defaults (ExecutiveSettings
# and wipe_planner.loop.Rules; `python -m wipe_ros.params wipe_planner.executive` lists them all).
/**:
  ros__parameters:
    use_sim_time: true
