# The three-node graph in realtime (`weightlift graph --mode realtime`): the simulator runs on the
# wall clock at 1 kHz with a zero-order hold of the last command and a watchdog, as a real arm
# driver would; a trial takes its real duration. Used with `--ros-args --params-file` by every node;
# the learner's schedule comes from a second file.
/**:
  ros__parameters:
    use_sim_time: false
arm_simulator:
  ros__parameters:
    mode: realtime
learner:
  ros__parameters:
    startup_timeout: 120.0
    trial_timeout: 30.0           # a trial lasts at most 5 s of wall time here
    settle_time: 0.05
