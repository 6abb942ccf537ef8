# Every node parameter's value when nothing else sets it (ROS 2 parameter-file format). The nodes
# declare their parameters with these values - ranges and meanings live with the node, values
# only here - and a graph file (graph_lockstep.yaml, graph_realtime.yaml) or `-p` overrides them.
# The learner's schedule, its search settings and seed come from config/learning.yaml.
arm_simulator:
  ros__parameters:
    mode: realtime                 # realtime | lockstep (read-only)
    payload_mass: 0.0              # kg; takes effect at the next ~/reset
    noise_q_std: 0.0               # rad
    noise_qd_std: 0.0              # rad/s
    noise_seed: 0
    watchdog_timeout: 0.1          # s (realtime)
    marker_period: 0.1             # s between /arm/markers (wall clock)
    rt_priority: 50                # SCHED_FIFO priority of the step thread (realtime), 0: none
    arm_file: arm.yaml
    arena_file: arena.yaml
motor_program:
  ros__parameters:
    rt_priority: 0
    arm_file: arm.yaml
    arena_file: arena.yaml
learner:
  ros__parameters:
    run: 0                         # output_dir/run_NNN
    output_dir: bags
    imitation: graph               # graph | in_process
    record: true                   # true, false or a list of topics
    verbose: false
    noise_q_std: 0.0
    noise_qd_std: 0.0
    noise_seed: 0                  # trial k's driver noise seed is noise_seed + k
    service_timeout: 10.0          # s per service answer
    startup_timeout: 60.0          # s for the driver and controller to come up
    trial_timeout: 60.0            # wall-clock s per trial before it is retried
    settle_time: 0.02              # s of recording after stop
    trial_retries: 2
    retry_lost_samples: true
    max_trials: 0                  # 0: no limit
    arm_file: arm.yaml
    arena_file: arena.yaml
view:
  ros__parameters:
    port: 8765                     # the Foxglove WebSocket server, on 127.0.0.1 only (0: any free)
    rate_hz: 50.0                  # joint states and scene updates per second of sample time
    arm_file: arm.yaml
    arena_file: arena.yaml
