# A reduced schedule for the demo and the tests: few trials per payload, a low cap. Everything
# not set here is config/learning.yaml's (the paper's), which every schedule file overrides.
learner:
  ros__parameters:
    schedule:
      max_payload: 1.5
      timing_trials: 8
      pd_trials: 24
