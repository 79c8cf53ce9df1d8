"""mocodec codec layer: motion model, kinematics, keyframes and the codec math (no file I/O)."""
