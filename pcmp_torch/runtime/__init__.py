"""The closed loop as library code: a :class:`Runner` executes (and learns) a skill on any :class:`Plant`;
batched learning runs (:mod:`~pcmp_torch.runtime.batched`) and sweeps (:mod:`~pcmp_torch.runtime.sweep`).

Modules: :mod:`~pcmp_torch.runtime.plant` (the protocol, its extras and the runner's NumPy port),
:mod:`~pcmp_torch.runtime.runner` (the loop), :mod:`~pcmp_torch.runtime.controller` (one control period,
the step a user's own loop calls), :mod:`~pcmp_torch.runtime.backends` (the back ends and what each
supports), :mod:`~pcmp_torch.runtime.records` (what a run records),
:mod:`~pcmp_torch.runtime.demo` (the demonstrated motion at a phase), :mod:`~pcmp_torch.runtime.deficit`
(the ``"deficit"`` learning signal), :mod:`~pcmp_torch.runtime.leader` (a measured leader and the sync
gate), :mod:`~pcmp_torch.runtime.sources` (where a leader's signal comes from: recorded, live, simulated),
:mod:`~pcmp_torch.runtime.sensors` (what a robot measures: a plant's state through noisy,
quantised, delayed sensors), :mod:`~pcmp_torch.runtime.timing` (where a run's time goes).
"""

from .backends import REGISTRY as BACKENDS
from .backends import Backend, check_backend
from .controller import StepController
from .deficit import AccelerationFilter
from .demo import Demonstration
from .leader import MeasuredLeader, SourceLeader
from .plant import ArrayBatch, ArrayPlant, BatchedPlant, BatchPort, OwnModel, Plant, PlantPort, check_batched_plant, check_plant
from .records import Log, PeriodRecord, StepRecord, sse_ratio
from .runner import LEARNERS, SIGNALS, Runner, frequency_schedule, make_learner
from .sensors import VELOCITIES, SensedBatchedPlant, SensedPlant
from .sources import LeaderSource, LiveSource, PhaseSource, RecordedSource, SyntheticSource
from .timing import Timings

__all__ = [
    "BACKENDS",
    "Backend",
    "StepController",
    "check_backend",
    "LEARNERS",
    "SIGNALS",
    "VELOCITIES",
    "AccelerationFilter",
    "ArrayBatch",
    "ArrayPlant",
    "BatchPort",
    "BatchedPlant",
    "Demonstration",
    "LeaderSource",
    "LiveSource",
    "Log",
    "MeasuredLeader",
    "OwnModel",
    "PeriodRecord",
    "PhaseSource",
    "Plant",
    "PlantPort",
    "RecordedSource",
    "Runner",
    "SensedBatchedPlant",
    "SensedPlant",
    "SourceLeader",
    "StepRecord",
    "SyntheticSource",
    "Timings",
    "check_batched_plant",
    "check_plant",
    "frequency_schedule",
    "make_learner",
    "sse_ratio",
]
