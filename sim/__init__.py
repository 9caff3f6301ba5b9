"""nutmon.sim: spacecraft model, the paper's analysis, the exact linear analysis, the design tool."""
