"""One name per concept: the state-space and p-k methods are named alike in requests and answers."""

from __future__ import annotations

import pytest

from app.examples.seed import seed_example
from worker.loop import run_once

pytestmark = pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)

MATCHED = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def test_method_spellings_are_one_method_and_answers_use_the_request_name(client, ctx, tenant) -> None:  # noqa: ANN001
    ids = seed_example(ctx, tenant[0], "acme")
    while run_once(ctx) is not None:
        pass
    url = f"/v1/models/{ids['model']}/flutter"
    answers = {}
    for spelling, name in (("state_space", "state_space"), ("state-space", "state_space"), ("pk", "pk"), ("p-k", "pk")):
        r = client.post(url, json={"variation": {"k_theta": 16.45}, "flight": MATCHED, "method": spelling})
        assert r.status_code == 200, (spelling, r.text)
        body = r.json()
        assert body["method"] == name and body["crossings"], spelling
        assert {c["method"] for c in body["crossings"]} == {name}, spelling
        answers[spelling] = body["flutter"]["dynamic_pressure"]
    assert answers["state-space"] == answers["state_space"] and answers["p-k"] == answers["pk"]
    # Both methods find the decoupled flutter point within 2 % of each other (RFA vs tabulated GAFs).
    assert answers["pk"] == pytest.approx(answers["state_space"], rel=0.02)
    r = client.post(url, json={"flight": MATCHED, "method": "statespace"})
    assert r.status_code == 422 and r.json()["field"] == "method"
