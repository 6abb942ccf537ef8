"""The command line (``weightlift``): argument types, the sub-commands, the graph runner and the
bag tools. Nothing below imports this layer."""
