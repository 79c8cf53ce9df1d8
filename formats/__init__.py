"""mocodec formats layer: mocap readers and writers, and the container."""
