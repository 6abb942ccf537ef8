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
    autostart: true                # configure + activate at start-up (lifecycle node)
    bare: false                    # true: only /joint_states + commands (a ros2_control arm)
# The adapter that makes a bare arm (arm_simulator with bare: true, or a ros2_control arm) into
# the full driver; it runs as node arm_simulator (docs/interfaces.md, "A bare arm").
driver_adapter:
  ros__parameters:
    mode: realtime                 # the bare arm's mode (read-only)
    payload_mass: 0.0              # kg the next ~/reset must have mounted
    mounted_payload: 0.0           # kg on the arm now
    operator_node: ""              # a simulator standing in for the operator; "": a person (a real arm)
    noise_q_std: 0.0               # accepted and ignored
    noise_qd_std: 0.0
    noise_seed: 0
    homing_frequency: 8.0          # rad/s, omega of the homing move's error dynamics
    homing_damping: 1.0            # zeta (1: critically damped)
    homing_speed: 4.0              # rad/s, the largest joint speed the homing move asks for
    homing_acceleration: 16.0      # rad/s^2, the largest joint acceleration of its retrace
    homing_clearance: 0.02         # m, every retrace line keeps it to obstacles and link 1-3 (read at start-up)
    homing_position_tolerance: 0.001   # rad
    homing_velocity_tolerance: 0.01    # rad/s
    homing_hold: 0.05              # s of arm time inside the tolerances
    homing_timeout: 30.0           # s of arm time
    homing_quiet: 0.2              # s (wall), lockstep: the arm idle on its newest sample first
    sample_timeout: 5.0            # s (wall clock) without a sample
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
    vanished_wait: 30.0            # s for a vanished driver or controller to come back (0: stop at once)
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
