"""cml.models."""
