# The paper's shaping schedule and SRS settings (SPEC §4): the one place these values live. Read
# by `weightlift learn` and by the learner node (section `learner`), which declares its schedule
# parameters with them; every other schedule file (learning_short.yaml) overrides what differs.
learner:
  ros__parameters:
    seed: 1
    optimizer: srs
    schedule:
      payload_start: 0.0
      payload_step: 0.25                 # kg added after each payload's two phases
      max_payload: 20.0                  # cap, kg
      timing_trials: 50                  # evaluations per timing phase (initial point included)
      pd_trials: 200                     # evaluations per PD phase (initial point included)
    srs:
      alpha: 0.3
      beta: 0.0
      timing:
        sigma: 0.10                      # s
        sigma_min: 0.01
        gamma: 0.95
      pd:
        sigma: 0.05                      # rad and gain units
        sigma_min: 0.01
        gamma: 0.99
