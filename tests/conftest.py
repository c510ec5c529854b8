import numpy as np
import pytest

from pcckit.model import load_model
from pcckit.symbolic import model_functions


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture(scope="session")
def fns(model):
    return model_functions(model)


def arr(x):
    return np.asarray(x, dtype=float)


# Deterministic property tests: the same examples on every run and machine.
from hypothesis import settings as _settings  # noqa: E402

_settings.register_profile("pcckit", derandomize=True, deadline=None, print_blob=True)
_settings.load_profile("pcckit")
