# Parameters of `python -m wipe_trajopt.node` that differ from its defaults (TrajoptSettings in
# wipe_trajopt/node.py; `python -m wipe_ros.params wipe_trajopt.node` lists them all).
/**:
  ros__parameters:
    use_sim_time: true
