"""The engine layer: trials run in-process, step by step (:mod:`.trial`) or as one compiled loop
(:mod:`.kernel`), both through the same formulas."""
