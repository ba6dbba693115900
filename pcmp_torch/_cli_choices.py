"""The command line's choices, as plain tuples: the parser is built from these without importing torch, MuJoCo
or NumPy (the modules that own the values import them). Each equals the library's own value;
tests/test_cli.py asserts so, and names the owner."""

ROBOTS = ("lwr4", "panda", "panda_elbow")
"""The robots and their tasks: the keys of :data:`pcmp_torch.tasks.TASKS`."""
LEARNERS = ("fel", "memory")
"""The P-TP's on-line learners: :data:`pcmp_torch.runtime.backends.LEARNERS`."""
SIGNALS = ("tau_b", "deficit")
"""The learning signals: :data:`pcmp_torch.runtime.backends.SIGNALS`."""
FREQ_BASES = ("poly", "gaussian")
"""The P-TP's frequency structures: :data:`pcmp_torch.torque.FREQ_BASES`."""
FUSED_BACKENDS = ("eager", "compile", "aoti")
"""The fused control step's back ends (``sweep --backend``): :data:`pcmp_torch.fused.BACKENDS`."""
BACKENDS = ("reference", *FUSED_BACKENDS)
"""Every control-step back end (``learn --backend``): the keys of :data:`pcmp_torch.runtime.backends.REGISTRY`."""
ENGINES = ("local", "ray")
"""Where a sweep runs: :data:`pcmp_torch.runtime.sweep.ENGINES`."""
VELOCITIES = ("differenced", "filtered", "true")
"""What the sensors report as the velocity (``learn --velocity``): :data:`pcmp_torch.runtime.sensors.VELOCITIES`."""
MAX_BITS = 48
"""The finest quantisation ``learn --sensor-bits`` takes: :data:`pcmp_torch.runtime.sensors.MAX_BITS`."""
PRESETS = {
    "recommended": {"freq_basis": "poly", "learner": "memory", "signal": "tau_b", "rate": 2.0},
    "model-based": {"freq_basis": "poly", "learner": "memory", "signal": "deficit", "rate": 2.0},
    "paper": {"freq_basis": "gaussian", "learner": "fel", "signal": "tau_b", "rate": 10.0},
    "swept": {"freq_basis": "gaussian", "learner": "fel", "signal": "tau_b", "rate": 5.0},
}
"""The named learning configurations (``learn --preset``): :data:`pcmp_torch.presets.PRESETS`."""
TASK_PRESETS = {"lwr4": "recommended", "panda": "recommended", "panda_elbow": "swept"}
"""Each robot's task's preset (the default of ``--preset``): ``pcmp_torch.tasks.TASKS[robot]().preset``."""
RATES = {"fel": 10.0, "memory": 2.0}
"""The default learning rate of each learner (``sweep --rate``): FEL's iota of ``runtime.make_learner`` (the paper's
10 1/s) and :class:`pcmp_torch.learn.MemoryFEL`'s default gain per period."""
