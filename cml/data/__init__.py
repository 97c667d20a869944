"""cml.data."""
