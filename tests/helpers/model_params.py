"""The registry's models as pytest parameters, for the tests that train, export or replay each one."""

from __future__ import annotations

import pytest

from seqdeepipc.nets import get_spec, list_models


def model_params() -> list:
    """Every registered model; the opt-in ones (outside the default study) are marked slow: they run in
    ``make test-full``, which keeps ``make test`` within CI's budget while a new model still gets the
    whole suite with no test edit."""
    return [m if get_spec(m).study else pytest.param(m, marks=pytest.mark.slow) for m in list_models()]
