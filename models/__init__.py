"""niswarm.models."""
