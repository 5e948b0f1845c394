# Parameters of `python -m wipe_control.node` that differ from its defaults (the dataclasses in
# wipe_control/node.py CONFIGS; `python -m wipe_ros.params wipe_control.node` lists them all).
/**:
  ros__parameters:
    use_sim_time: true
