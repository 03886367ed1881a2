"""Click commands, one module each; every command is a thin wrapper over library code."""
