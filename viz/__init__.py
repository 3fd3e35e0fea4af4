"""niswarm.viz."""
