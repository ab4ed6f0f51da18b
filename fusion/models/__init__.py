"""Model building blocks and the configurable detector."""
