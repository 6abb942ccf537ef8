# A reduced schedule for the demo and the tests: few trials per payload, a low cap.
learner:
  ros__parameters:
    seed: 1
    optimizer: srs
    schedule:
      payload_start: 0.0
      payload_step: 0.25
      max_payload: 1.5
      timing_trials: 8
      pd_trials: 24
    srs:
      alpha: 0.3
      beta: 0.0
      timing:
        sigma: 0.10
        sigma_min: 0.01
        gamma: 0.95
      pd:
        sigma: 0.05
        sigma_min: 0.01
        gamma: 0.99
