"""The closed loop as library code: the runner over a plant."""
