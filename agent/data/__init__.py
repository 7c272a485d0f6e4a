"""Data files shipped with the agent (benchmark sentences)."""
