"""The simulation layer: the arm's dynamics, contact geometry, the driver's plant, sensor noise and
the judgement of a trial (SPEC §1-2)."""
