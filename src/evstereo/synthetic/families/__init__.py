"""Scene families: each draws a random scene (primitives, rig trajectory, light) for one sequence."""
