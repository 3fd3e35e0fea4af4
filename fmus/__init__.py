"""niswarm.fmus."""
