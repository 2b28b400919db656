"""The server-rendered model pages: rendering, the query form, sign-in, tenancy and escaping."""

from __future__ import annotations

from html.parser import HTMLParser

import numpy as np
import pytest
import scipy.linalg as sl

from app.examples.bundled import example_aero, example_definition
from tests.helpers import wing_model_definition, wing_structure
from worker.loop import run_once

REQUIRED_CSP = ("default-src 'none'", "style-src 'unsafe-inline'", "img-src data:", "form-action 'self'")


VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}


class _Doc(HTMLParser):
    """Tables by id (rows of cells: text and data-value), elements by id with their text, all tags."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tables: dict[str, list[list[dict]]] = {}
        self.ids: dict[str, dict] = {}
        self.tags: list[str] = []
        self.attrs: list[tuple[str, dict]] = []
        self._open: list[tuple[str, str | None]] = []
        self._table: str | None = None
        self._cell: dict | None = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):  # noqa: ANN001
        a = {k: ("" if v is None else v) for k, v in attrs}
        self.tags.append(tag)
        self.attrs.append((tag, a))
        if "id" in a:
            self.ids[a["id"]] = {"tag": tag, **a, "text": ""}
        if tag not in VOID:
            self._open.append((tag, a.get("id")))
        if tag == "table":
            self._table = a.get("id") or f"anon-{len(self.tables)}"
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = {"tag": tag, "value": a.get("data-value"), "text": ""}
            self.tables[self._table][-1].append(self._cell)

    def handle_endtag(self, tag):  # noqa: ANN001
        if tag == "table":
            self._table = None
        elif tag in ("td", "th"):
            self._cell = None
        for i in range(len(self._open) - 1, -1, -1):
            if self._open[i][0] == tag:
                del self._open[i:]
                break

    def handle_data(self, data):  # noqa: ANN001
        if self._cell is not None:
            self._cell["text"] += data
        for _tag, ident in self._open:
            if ident is not None:
                self.ids[ident]["text"] += data

    def column(self, table: str, j: int) -> list[float]:
        rows = [r for r in self.tables[table] if r and r[0]["tag"] == "td"]
        return [float(r[j]["value"]) for r in rows]


def _build(client, ctx, *, aero: bool = False, name: str | None = None):  # noqa: ANN001, ANN202
    wing, st = wing_structure(client)
    if aero:
        from app.services.aero import store_aero
        from app.services.tenants import authenticate

        tid = authenticate(ctx, client.headers["X-API-Key"]).tenant_id
        row, _ = store_aero(ctx, tid, **example_aero(wing))
        defn = example_definition(st["id"], wing, row.id)
    else:
        defn = wing_model_definition(st["id"], wing)
    if name is not None:
        defn["name"] = name
    r = client.post("/v1/models", json=defn)
    assert r.status_code == 202, r.text
    return wing, defn, r.json()["id"]


def _direct_hz(wing, k_theta: float, n: int) -> np.ndarray:  # noqa: ANN001
    """Lowest n natural frequencies of the full finite-element model, solved directly."""
    K = wing.stiffness(k_theta)
    K = K.toarray() if hasattr(K, "toarray") else np.asarray(K)
    M = wing.M.toarray() if hasattr(wing.M, "toarray") else np.asarray(wing.M)
    lam = sl.eigh(K, M, eigvals_only=True, subset_by_index=[0, n - 1])
    return np.sqrt(np.maximum(lam, 0.0)) / (2 * np.pi)


def _check_headers(r) -> None:  # noqa: ANN001
    assert r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    for d in REQUIRED_CSP:
        assert d in csp, csp
    assert r.headers["x-content-type-options"] == "nosniff"


def test_ready_page_shows_status_definition_diagnostics_plot_and_form(client, ctx):  # noqa: ANN001
    wing, defn, mid = _build(client, ctx)
    assert run_once(ctx) == "succeeded"
    r = client.get(f"/models/{mid}")
    assert r.status_code == 200, r.text
    _check_headers(r)
    doc = _Doc(r.text)
    assert doc.ids["model-status"]["text"] == "ready"
    assert not any(t == "meta" and a.get("http-equiv") == "refresh" for t, a in doc.attrs)
    # Self-contained: no scripts, no external resources.
    assert "script" not in doc.tags
    assert not any(a.get("src") or (a.get("href") or "").startswith(("http:", "https:", "//")) for _t, a in doc.attrs)

    summary = client.get(f"/v1/models/{mid}").json()["summary"]
    basic = doc.column("basic-frequencies", 1)
    assert basic == summary["basic_frequencies_hz"]  # full-precision values, as stored
    # ...and they are the structure's frequencies at the basic k_theta: the lowest five
    # agree with a direct full-order eigen solution to 0.1 % (FM truncation error is ~0.01 %).
    ref = _direct_hz(wing, defn["basic"]["k_theta"], 5)
    assert np.allclose(basic[:5], ref, rtol=1e-3, atol=1e-6)
    rows = [row for row in doc.tables["basic-frequencies"] if row[0]["tag"] == "td"]
    fict = set(summary["fictitious_modes"])
    assert fict, "the example keeps one fictitious-mass mode"
    for i, row in enumerate(rows):
        assert ("fictitious-mass mode" in row[-1]["text"]) == (i in fict)

    var = doc.tables["variations"]
    assert var[1][0]["text"] == "k_theta" and float(var[1][3]["value"]) == defn["variations"][0]["nominal"]
    assert float(doc.tables["fictitious-masses"][1][2]["value"]) == defn["fictitious_masses"][0]["value"]

    plots = [a for t, a in doc.attrs if t == "svg"]
    assert [p.get("data-plot") for p in plots] == ["freq"]  # no aero: no root locus or flutter boundary
    assert "freq-mode-1" in doc.ids and "width" not in plots[0] and plots[0].get("viewbox")
    form = doc.ids["query-form"]
    assert form["tag"] == "form" and form["method"] == "get"
    assert doc.ids["v-k_theta"]["name"] == "k_theta"


def test_query_form_matches_the_json_api_and_a_direct_solution(client, ctx):  # noqa: ANN001
    wing, _defn, mid = _build(client, ctx)
    assert run_once(ctx) == "succeeded"
    k_dec = float(wing.k_theta_decoupled)
    r = client.get(f"/models/{mid}", params={"k_theta": repr(k_dec), "run": "1"})
    assert r.status_code == 200, r.text
    doc = _Doc(r.text)
    hz = doc.column("query-frequencies", 1)
    rad = doc.column("query-frequencies", 2)
    err = doc.column("query-frequencies", 3)
    api = client.post(f"/v1/models/{mid}/frequencies", json={"variation": {"k_theta": k_dec}}).json()
    assert hz == api["frequency_hz"][0] and rad == api["omega_rad_s"][0] and err == api["error_estimate"][0]
    # Independent check: the decoupled store-pitch case solved on the full model, 0.1 %.
    assert np.allclose(hz[:5], _direct_hz(wing, k_dec, 5), rtol=1e-3, atol=1e-6)
    basic = client.get(f"/models/{mid}")
    assert "query-frequencies" not in _Doc(basic.text).ids  # results only after a submission
    bad = client.get(f"/models/{mid}", params={"k_theta": "soft", "run": "1"})
    assert bad.status_code == 200 and "is not a number" in bad.text and "query-frequencies" not in _Doc(bad.text).ids


def test_aero_page_plots_and_flutter_query(client, ctx):  # noqa: ANN001
    wing, _defn, mid = _build(client, ctx, aero=True)
    assert run_once(ctx) == "succeeded"
    page = client.get(f"/models/{mid}")
    assert page.status_code == 200
    doc = _Doc(page.text)
    assert [a.get("data-plot") for t, a in doc.attrs if t == "svg"] == ["freq", "rl", "vg", "flutter"], [
        v["text"] for k, v in doc.ids.items() if k == "plots"]
    assert "rl-branch-1" in doc.ids and "flutter-q_F" in doc.ids and "vg-damping-1" in doc.ids
    ids = [a["id"] for _t, a in doc.attrs if "id" in a]
    assert len(ids) == len(set(ids)), "ids of the inlined plots must not collide"
    aero = client.get(f"/v1/models/{mid}").json()["summary"]["aero"]
    assert doc.ids["aero"]
    assert aero["method"] in page.text and float(doc.ids["fit-rms"]["text"]) == pytest.approx(aero["fit_rms_error_max"], rel=1e-3)

    flight = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}
    k_dec = float(wing.k_theta_decoupled)
    form = {"k_theta": repr(k_dec), "run": "1", "flight:condition": "matched", "flight:density": "1.225",
            "flight:V_min": "1", "flight:V_max": "110"}
    for method in ("state_space", "pk"):
        r = client.get(f"/models/{mid}", params={**form, "flight:method": method})
        assert r.status_code == 200
        d = _Doc(r.text)
        assert "q-flutter" in d.ids, r.text[-3000:]
        q_F = float(d.ids["q-flutter"]["data-value"])
        api = client.post(f"/v1/models/{mid}/flutter",
                          json={"variation": {"k_theta": k_dec}, "flight": flight, "method": method}).json()
        assert q_F == api["flutter"]["dynamic_pressure"]
        assert d.column("query-flutter", 2) == [c["dynamic_pressure"] for c in api["crossings"]]
    # Independent of the search: at the page's state-space (q_F, V_F) the Eq. 14 system
    # matrix has a root on the imaginary axis at i*omega_F (1e-4 of omega_F; q_rtol is 1e-6).
    r = client.get(f"/models/{mid}", params={**form, "flight:method": "state_space"})
    d = _Doc(r.text)
    first = [row for row in d.tables["query-flutter"] if row[0]["tag"] == "td" and row[0]["text"] == "flutter"
             and row[1]["text"] == "destabilizing"][0]
    q_F, V_F, f_F = (float(first[j]["value"]) for j in (2, 3, 4))
    assert V_F == pytest.approx(np.sqrt(2 * q_F / 1.225), rel=1e-9)
    A = np.array(client.post(f"/v1/models/{mid}/state-space",
                             json={"variation": {"k_theta": k_dec}, "dynamic_pressure": q_F, "velocity": V_F}).json()["A"])
    lam = np.linalg.eigvals(A)
    w_F = 2 * np.pi * f_F
    assert np.min(np.abs(lam - 1j * w_F)) < 1e-4 * w_F
    bad = client.get(f"/models/{mid}", params={**form, "flight:density": "-1"})
    assert bad.status_code == 200 and "density" in _Doc(bad.text).ids.get("results", {}).get("text", "")


def test_login_cookie_flow(client, ctx, tenant):  # noqa: ANN001
    _wing, _defn, mid = _build(client, ctx)
    assert run_once(ctx) == "succeeded"
    key = client.headers.pop("X-API-Key")
    r = client.get(f"/models/{mid}")
    assert r.status_code == 401 and r.headers["content-type"].startswith("text/html")
    doc = _Doc(r.text)
    assert doc.ids["login-form"]["action"] == "/login" and doc.ids["login-form"]["method"] == "post"
    assert any(a.get("name") == "next" and a.get("value") == f"/models/{mid}" for _t, a in doc.attrs)
    assert client.get("/login").status_code == 200

    wrong = client.post("/login", data={"key": "fx_wrong", "next": f"/models/{mid}"}, follow_redirects=False)
    assert wrong.status_code == 401 and "invalid or revoked" in wrong.text and "set-cookie" not in wrong.headers
    ok = client.post("/login", data={"key": key, "next": f"/models/{mid}"}, follow_redirects=False)
    assert ok.status_code == 303 and ok.headers["location"] == f"/models/{mid}"
    cookie = ok.headers["set-cookie"]
    assert cookie.startswith("fictus_session=fs_") and "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
    assert key not in cookie, "the cookie carries a session token, never the API key"
    token = cookie.split(";", 1)[0].split("=", 1)[1]
    page = client.get(f"/models/{mid}")
    assert page.status_code == 200 and _Doc(page.text).ids["model-status"]["text"] == "ready"
    assert client.get("/models").status_code == 200 and mid in client.get("/models").text

    # No open redirect, no cross-site sign-in.
    ext = client.post("/login", data={"key": key, "next": "//evil.example/x"}, follow_redirects=False)
    assert ext.headers["location"] == "/models"
    token = ext.headers["set-cookie"].split(";", 1)[0].split("=", 1)[1]   # the browser's current session
    cross = client.post("/login", data={"key": key}, headers={"Origin": "https://evil.example"}, follow_redirects=False)
    assert cross.status_code == 403 and "set-cookie" not in cross.headers

    out = client.post("/logout", follow_redirects=False)
    assert out.status_code == 303
    cleared = out.headers["set-cookie"]
    assert cleared.startswith("fictus_session=") and ("Max-Age=0" in cleared or "expires=" in cleared.lower())
    client.cookies.clear()
    assert client.get(f"/models/{mid}").status_code == 401
    # Sign-out ends the session on the server: a copy of the old cookie no longer works.
    stale = client.get(f"/models/{mid}", cookies={"fictus_session": token})
    assert stale.status_code == 401 and "login-form" in _Doc(stale.text).ids


def test_revoking_a_key_ends_its_browser_sessions_and_sessions_expire(client, ctx, tenant, settings):  # noqa: ANN001
    from datetime import timedelta

    from app.db.models import ApiKey, WebSession
    from app.services.tenants import revoke_key

    key = client.headers.pop("X-API-Key")
    ok = client.post("/login", data={"key": key}, follow_redirects=False)
    token = ok.headers["set-cookie"].split(";", 1)[0].split("=", 1)[1]
    assert client.get("/models", cookies={"fictus_session": token}).status_code == 200
    # An expired session is refused even before its key is revoked.
    with ctx.db.session() as s:
        row = s.query(WebSession).one()
        row.expires_at = row.created_at - timedelta(seconds=1)
    ctx.auth.clear()
    assert client.get("/models", cookies={"fictus_session": token}).status_code == 401
    ok = client.post("/login", data={"key": key}, follow_redirects=False)
    token = ok.headers["set-cookie"].split(";", 1)[0].split("=", 1)[1]
    assert client.get("/models", cookies={"fictus_session": token}).status_code == 200
    with ctx.db.session() as s:
        key_id = s.query(ApiKey).filter(ApiKey.tenant_id == tenant[0]).one().id
    revoke_key(ctx, key_id)
    assert client.get("/models", cookies={"fictus_session": token}).status_code == 401


def test_session_cookie_is_secure_over_https_and_expires_with_the_session(ctx, settings, tenant):  # noqa: ANN001
    from fastapi.testclient import TestClient

    from app.main import create_app

    app = create_app(settings, ctx=ctx)
    for scheme in ("https", "http"):
        with TestClient(app, base_url=f"{scheme}://testserver") as c:
            ok = c.post("/login", data={"key": tenant[1]}, follow_redirects=False)
            assert ok.status_code == 303, ok.text[:300]
            attrs = [a.strip().lower() for a in ok.headers["set-cookie"].split(";")]
            # Over https the browser must never send the token in clear; plain http is the local default.
            assert ("secure" in attrs) == (scheme == "https"), attrs
            assert f"max-age={int(settings.session_seconds)}" in attrs, attrs


def test_wrong_key_401_and_other_tenant_404(client, ctx):  # noqa: ANN001
    from app.services.tenants import create_key, create_tenant

    _wing, _defn, mid = _build(client, ctx)
    assert run_once(ctx) == "succeeded"
    r = client.get(f"/models/{mid}", headers={"X-API-Key": "fx_not-a-key"})
    assert r.status_code == 401 and "login-form" in _Doc(r.text).ids
    _check_headers(r)
    other = create_key(ctx, create_tenant(ctx, "other"))[1]
    r = client.get(f"/models/{mid}", headers={"X-API-Key": other})
    assert r.status_code == 404 and r.headers["content-type"].startswith("text/html")
    assert mid in r.text and "k_theta" not in r.text  # nothing of the model leaks
    assert client.get("/models", headers={"X-API-Key": other}).text.count(mid) == 0
    assert client.get("/models/md_missing").status_code == 404


def test_escaping_and_pending_page_refreshes(client, ctx):  # noqa: ANN001
    evil = "<script>alert('x')</script> & \"quoted\""
    _wing, _defn, mid = _build(client, ctx, name=evil)
    pending = client.get(f"/models/{mid}")
    assert pending.status_code == 200
    doc = _Doc(pending.text)
    assert doc.ids["model-status"]["text"] == "queued"
    assert any(t == "meta" and a.get("http-equiv") == "refresh" for t, a in doc.attrs)
    assert "build-progress" in doc.ids
    assert run_once(ctx) == "succeeded"
    for r in (pending, client.get(f"/models/{mid}", params={"k_theta": "<img src=x onerror=alert(1)>", "run": "1"})):
        assert "<script>" not in r.text and "<img src=x" not in r.text
        assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; &quot;quoted&quot;" in r.text
        d = _Doc(r.text)
        assert "script" not in d.tags and "img" not in d.tags
        assert d.ids["model-name"]["text"] == evil
    assert "&lt;img src=x onerror=alert(1)&gt;" in r.text


def test_list_error_and_login_pages_escape_user_text(client, ctx):  # noqa: ANN001
    evil = "<script>alert('x')</script> & \"quoted\""
    escaped = "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; &quot;quoted&quot;"
    _wing, _defn, mid = _build(client, ctx, name=evil)
    listing = client.get("/models")
    assert listing.status_code == 200 and escaped in listing.text
    d = _Doc(listing.text)
    assert "script" not in d.tags
    assert [c["text"] for c in d.tables["anon-0"][1][:2]] == [evil, mid]

    missing = client.get("/models/md_<img src=x onerror=alert(1)>")
    assert missing.status_code == 404 and missing.headers["content-type"].startswith("text/html")
    assert "<img" not in missing.text and "img" not in _Doc(missing.text).tags
    assert "md_&lt;img src=x onerror=alert(1)&gt;" in missing.text  # the id is echoed, escaped

    target = '/models/x"><script>alert(1)</script>'
    for r in (client.get("/login", params={"next": target}),
              client.post("/login", data={"key": "fx_wrong", "next": target}, follow_redirects=False)):
        assert "<script>" not in r.text
        d = _Doc(r.text)
        assert "script" not in d.tags
        assert [a["value"] for t, a in d.attrs if t == "input" and a.get("name") == "next"] == [target]


def test_model_page_shows_divergence_where_the_service_finds_it(client, ctx):  # noqa: ANN001
    """Above k_theta ~ 35 the example has no flutter in the page's default range but diverges at q ~ 4040:
    the page must draw and state the divergence, on the structural branch whose static stiffness vanishes."""
    from app.services import pages
    from app.services.queries import load_reduced
    from app.services.tenants import authenticate

    _wing, _defn, mid = _build(client, ctx, aero=True)
    assert run_once(ctx) == "succeeded"
    tid = authenticate(ctx, client.headers["X-API-Key"]).tenant_id
    flight = pages._default_flight(load_reduced(ctx, tid, mid))
    k = 100.0
    api = client.post(f"/v1/models/{mid}/flutter", json={"variation": {"k_theta": k}, "flight": flight}).json()
    assert api["flutter"] is None and api["divergence"] is not None, api["crossings"]
    q_D = api["divergence"]["dynamic_pressure"]
    assert api["divergence"]["branch"]["kind"] == "structural" and api["divergence"]["branch"]["mode"] >= 1

    page = client.get(f"/models/{mid}")
    doc = _Doc(page.text)
    assert "flutter-q_D" in doc.ids and "divergence-note" in doc.ids          # drawn beside q_F
    assert "rl-divergence-1" in doc.ids and "vg-divergence-1-damping" in doc.ids
    assert "no flutter in range" not in page.text                           # the old, wrong claim

    form = {"k_theta": repr(k), "run": "1", "flight:condition": "nonmatched",
            "flight:velocity": repr(flight["velocity"]), "flight:q_min": "0",
            "flight:q_max": repr(flight["q_range"][1])}
    r = client.get(f"/models/{mid}", params=form)
    d = _Doc(r.text)
    assert "q-flutter" not in d.ids and float(d.ids["q-divergence"]["data-value"]) == q_D
    assert d.ids["divergence-mode"]["text"] == f"mode {api['divergence']['branch']['mode']}"
    assert "No flutter or divergence" not in r.text
    rows = [row for row in d.tables["query-flutter"] if row[0]["tag"] == "td"]
    assert [(row[0]["text"], row[6]["text"].strip()) for row in rows] == [
        ("divergence", f"structural {api['divergence']['branch']['mode']}")]
    # Independent of the search: at q_D the Eq. 14 system matrix has a root at s = 0 (to 1e-6 of its
    # spectral radius; q_rtol is 1e-6).
    A = np.array(client.post(f"/v1/models/{mid}/state-space",
                             json={"variation": {"k_theta": k}, "dynamic_pressure": q_D,
                                   "velocity": flight["velocity"]}).json()["A"])
    lam, vec = np.linalg.eig(A)
    i0 = int(np.argmin(np.abs(lam)))
    assert abs(lam[i0]) < 1e-6 * np.max(np.abs(lam))
    # ...and the named mode is the one that divergence statically deforms: the s = 0 eigenvector's
    # modal part projects mostly on that undamped mode of the actual case (Eq. 23 order).
    from app.services import stability as stab

    entry = load_reduced(ctx, tid, mid)
    vals = entry.basic[None, :].copy()
    vals[0, 0] = k
    GM, _GB, GK = (np.asarray(m[0]) for m in stab._matrices(entry, vals, "GB_ba"))
    n = GM.shape[0]
    xi = vec[:n, i0]
    _w, chi = sl.eigh(GK, GM)
    assert int(np.argmax(np.abs(chi.T @ GM @ xi))) + 1 == api["divergence"]["branch"]["mode"]


def test_query_results_say_when_the_case_is_unstable_from_the_start(client, ctx):  # noqa: ANN001
    """A negative store spring: the JSON answer's unstable_at_start and its warning are on the page too,
    and the nominal case's page has neither."""
    _wing, _defn, mid = _build(client, ctx, aero=True)
    assert run_once(ctx) == "succeeded"
    flight = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}
    form = {"run": "1", "flight:condition": "matched", "flight:density": "1.225", "flight:V_min": "1",
            "flight:V_max": "110"}
    api = client.post(f"/v1/models/{mid}/flutter", json={"variation": {"k_theta": -5.0}, "flight": flight}).json()
    (root,) = api["unstable_at_start"]
    d = _Doc(client.get(f"/models/{mid}", params={**form, "k_theta": "-5.0"}).text)
    assert "Unstable at the start of the range" in d.ids["unstable-at-start"]["text"]
    assert f"mode {root['branch']['mode']}" in d.ids["unstable-at-start"]["text"]
    assert "unstable at the low end of the flight range" in d.ids["flutter-warnings"]["text"]
    nominal = _Doc(client.get(f"/models/{mid}", params={**form, "k_theta": "470.0"}).text)
    assert "unstable-at-start" not in nominal.ids and "q-flutter" in nominal.ids


def test_readme_documents_the_pages():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("## Pages in the browser", 1)[1].split("\n## ", 1)[0]
    for path in ("`/login`", "`/models`", "`/models/{id}`"):
        assert path in section
    assert "divergence" in section and "V-g" in section
