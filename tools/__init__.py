"""mocodec tools layer: the command line, reports and benchmarks."""
