import numpy as np
import pytest

from pcckit.symbolic import load_model, model_functions


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture(scope="session")
def fns(model):
    return model_functions(model)


def arr(x):
    return np.asarray(x, dtype=float)
