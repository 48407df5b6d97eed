"""Scenario -> MuJoCo world: terrain, landmarks, hazards, rover, stereo rig (the only MuJoCo-building layer)."""
