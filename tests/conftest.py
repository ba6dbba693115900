import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
# Simulation loops run in float64 (docs/design.md, section 'Validation, dtype and device'); float32 is tested explicitly.
torch.set_default_dtype(torch.float64)


@pytest.fixture(autouse=True)
def _keep_float64_default():
    yield
    torch.set_default_dtype(torch.float64)
