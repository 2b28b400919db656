"""Variation values of a frequency query as an (N, P) array (app.services.queries.values_matrix)."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InvalidInput
from app.services.queries import CachedModel, values_matrix


def _entry() -> CachedModel:
    return CachedModel(model_id="m", tenant_id="t", build_version=1, names=["k", "m", "c"],
                       basic=np.array([1.0, 2.0, 3.0]), n_dof=4, labels=None, fictitious_modes=[],
                       threshold=2e-3, reduced=None)


def _one_by_one(entry: CachedModel, variations: list[dict[str, float]]) -> np.ndarray:
    return np.vstack([values_matrix(entry, variation=v) for v in variations])


@pytest.mark.parametrize("variations", [
    [{"k": 5.0, "c": 7.0}, {"k": 6.0, "c": 8.0}, {"k": -1.0, "c": 0.5}],     # the same names in every case
    [{"c": 7.0, "k": 5.0}, {"k": 6.0, "c": 8.0}],                            # other order
    [{"k": 5.0}, {"m": 9.0}, {}, {"k": 1.5, "m": 0.25, "c": 4.0}],           # different names
    [{}, {}],
])
def test_variations_match_single_cases(variations):  # noqa: ANN001
    entry = _entry()
    got = values_matrix(entry, variations=variations)
    assert got.shape == (len(variations), 3)
    assert np.array_equal(got, _one_by_one(entry, variations))


def test_unknown_name_is_reported_on_its_case():
    entry = _entry()
    for variations, where in (([{"k": 1.0}, {"kk": 2.0}], "variations[1]"), ([{"x": 1.0}, {"x": 2.0}], "variations[0]")):
        with pytest.raises(InvalidInput) as exc:
            values_matrix(entry, variations=variations)
        assert exc.value.field == where and "unknown variation name" in str(exc.value)


def test_non_finite_value_is_refused_naming_the_parameter():
    with pytest.raises(InvalidInput) as exc:
        values_matrix(_entry(), variations=[{"k": 1.0, "m": 2.0}, {"k": 1.0, "m": float("inf")}])
    assert exc.value.field == "variations" and str(exc.value).startswith("m = inf")
