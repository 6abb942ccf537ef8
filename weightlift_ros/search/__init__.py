"""The search layer: simple random search (paper Table 1), the evolution strategies beside it, and
the shaping schedule that runs them over payloads."""
