"""cml.robot."""
