"""CSV downloads name their columns like the JSON fields of the same answer (one name per concept)."""

from __future__ import annotations

import re

import numpy as np

from app.schemas.responses import SweepResult
from app.services.stability import sweep_csv
from app.services.sweep_jobs import monte_carlo_csv

RESULT = {"all_parameters": ["k_theta"], "values": [[1.0], [2.0]], "frequency_hz": [[3.0, 5.0], [3.1, 5.2]],
          "flutter_dynamic_pressure": [1400.0, None], "flutter_frequency_hz": [27.6, None], "flutter_mode": [4, None],
          "divergence_dynamic_pressure": [4042.0, 4042.0], "unstable_at_start": [False, True],
          "units": {"dynamic_pressure": "Pa", "parameters": {}}}


def _columns(csv: bytes) -> list[str]:
    return [re.sub(r" \[[^]]*\]$", "", c) for c in csv.decode().splitlines()[0].split(",")]


def test_sweep_csv_columns_are_the_json_fields():
    cols = _columns(sweep_csv(RESULT))
    q_cols = [c for c in cols if "dynamic_pressure" in c or c.endswith("_q")]
    assert q_cols == ["flutter_dynamic_pressure", "divergence_dynamic_pressure"]
    fields = set(SweepResult.model_fields)
    assert set(cols) - {"k_theta", "f1_hz", "f2_hz"} <= fields, set(cols) - fields
    assert cols[-1] == "unstable_at_start"
    assert [r.split(",")[-1] for r in sweep_csv(RESULT).decode().splitlines()[1:]] == ["false", "true"]


def test_monte_carlo_csv_names_q_as_the_sweep_does():
    arrays = {"values": np.array([[1.0]]), "q_F": np.array([1400.0]), "f_F_hz": np.array([27.6]),
              "mode": np.array([4]), "q_D": np.array([np.nan])}
    cols = _columns(monte_carlo_csv(RESULT, arrays))
    assert cols == ["k_theta", "flutter_dynamic_pressure", "flutter_frequency_hz", "flutter_mode",
                    "divergence_dynamic_pressure", "unstable_at_start"]
    assert set(cols[1:]) <= set(SweepResult.model_fields)
