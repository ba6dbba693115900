import atexit
import os
import shutil
import tempfile

os.environ.setdefault("OMP_NUM_THREADS", "1")
# the AOTInductor package cache of this test session only: every session builds each configuration once
os.environ["PCMP_TORCH_CACHE"] = tempfile.mkdtemp(prefix="pcmp_torch_test_cache_")
atexit.register(shutil.rmtree, os.environ["PCMP_TORCH_CACHE"], ignore_errors=True)

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
# Simulation loops run in float64 (docs/design.md, section 'Validation, dtype and device'); float32 is tested explicitly.
torch.set_default_dtype(torch.float64)


@pytest.fixture(autouse=True)
def _keep_float64_default():
    yield
    torch.set_default_dtype(torch.float64)
