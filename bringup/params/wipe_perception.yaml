# Parameters of `python -m wipe_perception.node` that differ from its defaults (PerceptionSettings
# in wipe_perception/node.py; `python -m wipe_ros.params wipe_perception.node` lists them all).
/**:
  ros__parameters:
    use_sim_time: true
