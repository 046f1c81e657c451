"""Fixtures of the model tests (helpers live in ynet_testing.py)."""

import pytest
from ynet_testing import MODEL_CLASSES


@pytest.fixture(params=list(MODEL_CLASSES))
def kind(request):
    return request.param
