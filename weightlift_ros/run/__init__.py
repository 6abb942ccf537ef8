"""The run layer: whole learning runs - the loop, run folders on disk, and many runs in parallel."""
