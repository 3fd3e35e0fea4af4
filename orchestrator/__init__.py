"""niswarm.orchestrator."""
