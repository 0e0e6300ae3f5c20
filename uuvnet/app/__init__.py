"""Tooling users touch: scenario files and their errors, recording, plotting, replay,
batches, and the command line."""
