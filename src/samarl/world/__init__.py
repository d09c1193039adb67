"""World layer: terrain, obstacles, AUV dynamics, targets and ocean currents (docs/environment.md: World)."""
