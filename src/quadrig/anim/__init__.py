"""Animation: clips, keyframed IK targets, procedural gaits."""
