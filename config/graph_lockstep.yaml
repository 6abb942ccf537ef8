# The three-node graph in lockstep (`weightlift graph`, the default): the simulator integrates one
# step per command, so the graph runs as fast as it can and is deterministic - a lockstep trial
# costs exactly what the in-process evaluation of the same policy costs. Used with
# `--ros-args --params-file` by every node; the learner's schedule comes from a second file
# (config/learning_short.yaml by default, config/learning.yaml for the paper's).
/**:
  ros__parameters:
    use_sim_time: false
arm_simulator:
  ros__parameters:
    mode: lockstep
learner:
  ros__parameters:
    startup_timeout: 120.0        # s for the simulator and controller to come up
