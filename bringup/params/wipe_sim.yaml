# Parameters of `python -m wipe_sim.node` that differ from its defaults (SimSettings in
# wipe_sim/node.py; `python -m wipe_ros.params wipe_sim.node` lists them all).
# The sim is the clock source: it never uses sim time itself.
/**:
  ros__parameters:
    use_sim_time: false
