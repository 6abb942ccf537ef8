# The arm, the task and the motor program's fixed constants (SPEC §1-3), in the ROS 2
# parameter-file format. Every node and the in-process core read this one file.
/**:
  ros__parameters:
    arm:
      joint_names: [shoulder, elbow, wrist]
      link_lengths: [1.0, 1.0, 1.0]          # m
      link_masses: [1.0, 1.0, 1.0]           # kg, uniform slender rods
      gravity: 9.81                          # m/s^2 along -y
      torque_limit: 50.0                     # Nm, every joint
      limited_joints: [false, true, true]    # the shoulder is unlimited
      joint_limit_deg: 150.0                 # |q2|, |q3| <= 150 deg
      dt: 0.001                              # s, Euler step
      integrator: explicit                   # explicit | semi_implicit
      substeps: 1                            # k: in-process controller + Euler at dt/k (docs/model.md, Chatter); 1 = the paper
    task:
      start_deg: [0.0, 0.0, 0.0]
      goal_deg: [-180.0, 0.0, 0.0]
      goal_position_tolerance_deg: 5.0
      goal_velocity_tolerance: 0.5           # rad/s
      max_duration: 5.0                      # s
      failure_cost: 500.0                    # Nm*s
    motor_program:
      via_point_deg: [-150.0, -120.0, -90.0]
      kp: 1000.0                             # Nm/rad
      kv: 250.0                              # Nm*s/rad
      convergence_threshold_deg: 5.0         # imitation trial: max |theta* - theta|
