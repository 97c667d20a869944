"""cml.train."""
