"""The model layer: the arm, the task and the arena as plain data read from ``config/*.yaml``,
with their units and allowed ranges. No formula lives here."""
