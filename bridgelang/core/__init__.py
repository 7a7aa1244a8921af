"""The episode contract every command reads and writes: case, run configuration, record, observation."""
