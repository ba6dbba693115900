"""The closed loop as library code: batched learning runs (:mod:`.batched`) and sweeps (:mod:`.sweep`)."""
