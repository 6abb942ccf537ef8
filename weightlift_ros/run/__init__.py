"""The run layer: whole learning runs - the loop, run folders on disk, and many runs in parallel -
and the processes they run in: the one process supervisor and the one table of exit codes."""
