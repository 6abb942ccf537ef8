# A diagnostic_aggregator analyzer for the driver's statuses (docs/interfaces.md, /diagnostics):
# the four stable names "arm_simulator: driver | protective stop | watchdog | reset" in one group,
# each expected (a missing one is reported, not silently absent), the prefix removed in the tree.
#   ros2 run diagnostic_aggregator aggregator_node --ros-args --params-file config/diagnostic_aggregator.yaml
analyzers:
  ros__parameters:
    path: Weightlifter
    arm_simulator:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Arm simulator
      startswith: ["arm_simulator: "]
      expected: ["arm_simulator: driver", "arm_simulator: protective stop",
                 "arm_simulator: watchdog", "arm_simulator: reset"]
      remove_prefix: ["arm_simulator: "]
      timeout: 5.0                 # s; every status comes once a second
