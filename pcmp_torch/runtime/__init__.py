"""The closed loop as library code: batched learning runs (:mod:`pcmp_torch.runtime.batched`) and sweeps
(:mod:`pcmp_torch.runtime.sweep`)."""
