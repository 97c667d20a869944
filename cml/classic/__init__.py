"""cml.classic."""
