"""The model page in a real headless Chromium against a live ``python -m app serve``.

Signs in through the login form, waits on the meta refresh until the bundled
example is built, checks that the inline SVG plots are laid out with a
nonzero size, submits the query form for the decoupled pitch spring and
reads the results table, and saves full-page screenshots to the test's tmp
directory.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

import httpx
import pytest
from tests.helpers import embedded_server

ROOT = Path(__file__).resolve().parents[1]
CHROME_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--window-size=1280,1600")


def _chromium() -> str | None:
    for cand in (os.environ.get("CHROME_BIN"), "/usr/lib/chromium/chromium", shutil.which("chromium"),
                 shutil.which("chromium-browser"), shutil.which("google-chrome")):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    return None


def _chromedriver() -> str | None:
    for cand in (os.environ.get("CHROMEDRIVER"), shutil.which("chromedriver"), "/usr/lib/chromium/chromedriver"):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    return None


@pytest.fixture
def server(tmp_path):  # noqa: ANN001, ANN201
    """A live server on the embedded database: (base url, API key, example model id)."""
    with embedded_server(tmp_path) as (base, key, model, text):
        # The banner points a new user at the pages, not only at /docs.
        assert f"web pages:       {base}/login" in text and f"then {base}/models" in text, text
        assert f"its page:        {base}/models/{model}" in text, text
        yield base, key, model


@contextlib.contextmanager
def chrome_driver(tmp_path: Path, monkeypatch, extra_flags: tuple[str, ...] = ()):  # noqa: ANN001, ANN201
    """A headless Chromium driven by Selenium, with its profile under ``tmp_path``."""
    chrome = _chromium()
    if chrome is None:
        pytest.skip("no chromium binary found (apt-get install -y chromium chromium-driver, or set CHROME_BIN)")
    driver_path = _chromedriver()
    assert driver_path, f"chromium found at {chrome} but no chromedriver (apt-get install -y chromium-driver)"
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    # Both paths are given: Selenium Manager must not try to download anything.
    monkeypatch.setenv("SE_OFFLINE", "true")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for flag in (*CHROME_FLAGS, *extra_flags):
        opts.add_argument(flag)
    profile = tmp_path / "chrome-profile"
    profile.mkdir()
    opts.add_argument(f"--user-data-dir={profile}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = Service(executable_path=driver_path, log_output=str(tmp_path / "chromedriver.log"))
    drv = webdriver.Chrome(options=opts, service=service)
    drv.set_page_load_timeout(90)
    try:
        yield drv
    finally:
        drv.quit()


@pytest.fixture
def browser(tmp_path, monkeypatch):  # noqa: ANN001, ANN201
    with chrome_driver(tmp_path, monkeypatch) as drv:
        yield drv


def _screenshot(drv, path: Path) -> None:  # noqa: ANN001
    height = drv.execute_script("return document.documentElement.scrollHeight")
    drv.set_window_size(1280, min(max(int(height) + 40, 800), 12000))
    assert drv.save_screenshot(str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_model_page_in_headless_chromium(server, browser, tmp_path):  # noqa: ANN001
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as EC
    from selenium.webdriver.support.ui import Select, WebDriverWait

    from app.examples.bundled import example_wing

    base, key, model = server
    drv = browser
    wait = WebDriverWait(drv, 120, poll_frequency=0.25)

    # Without the key the page is the 401 sign-in form; signing in lands on the model page.
    drv.get(f"{base}/models/{model}")
    assert drv.find_element(By.ID, "login-form").is_displayed()
    drv.find_element(By.ID, "api-key").send_keys("fx_wrong")
    drv.find_element(By.CSS_SELECTOR, "#login-form button[type=submit]").click()
    # The sign-in page itself may show an error line; wait for the new page's (a stale element otherwise).
    assert wait.until(EC.text_to_be_present_in_element((By.CSS_SELECTOR, "p.error"), "invalid or revoked"))
    drv.find_element(By.ID, "api-key").send_keys(key)
    drv.find_element(By.CSS_SELECTOR, "#login-form button[type=submit]").click()
    wait.until(lambda d: d.current_url.split("?")[0].endswith(f"/models/{model}"))
    cookie = drv.get_cookie("fictus_session")
    assert cookie and cookie["httpOnly"] and cookie["sameSite"] == "Strict"
    assert drv.execute_script("return document.cookie") == ""  # HttpOnly: invisible to scripts
    drv.get_log("browser")  # drain: the two 401 answers above are logged as network errors

    # The meta refresh reloads the page until the worker has built the example.
    seen = set()

    def ready(d):  # noqa: ANN001, ANN202
        els = d.find_elements(By.ID, "model-status")
        if not els:
            return False
        try:
            status = els[0].text
        except Exception:  # noqa: BLE001 - the element went stale under a reload
            return False
        seen.add(status)
        if status in ("queued", "building"):
            assert d.find_elements(By.CSS_SELECTOR, "meta[http-equiv=refresh]")
        return status in ("ready", "failed")

    wait.until(ready)
    assert drv.find_element(By.ID, "model-status").text == "ready", seen
    assert not drv.find_elements(By.CSS_SELECTOR, "meta[http-equiv=refresh]")

    plots = drv.find_elements(By.CSS_SELECTOR, "svg.plot")
    assert [p.get_attribute("data-plot") for p in plots] == ["freq", "rl", "vg", "flutter"]
    for p in plots:
        size = p.size
        assert p.is_displayed() and size["width"] > 300 and size["height"] > 200, (p.get_attribute("data-plot"), size)
    # The data lines themselves are rendered, not just empty frames.
    for sel in ("#freq-mode-1 path", "#rl-branch-1 path", "#vg-damping-1 path", "#flutter-q_F path",
                "#flutter-q_D path"):
        box = drv.execute_script("const r = document.querySelector(arguments[0]).getBoundingClientRect();"
                                 "return [r.width, r.height];", sel)
        assert max(box) > 20, (sel, box)
    basic_rows = drv.find_elements(By.CSS_SELECTOR, "#basic-frequencies tbody tr")
    assert len(basic_rows) == 14
    assert len(drv.find_elements(By.CSS_SELECTOR, "#basic-frequencies tr.fict")) == 1
    _screenshot(drv, tmp_path / "model-page.png")

    # Query the decoupled pitch spring with a matched flight range.
    k_dec = float(example_wing().k_theta_decoupled)
    field = drv.find_element(By.ID, "v-k_theta")
    field.clear()
    field.send_keys(repr(k_dec))
    Select(drv.find_element(By.ID, "f-condition")).select_by_value("matched")
    for ident, value in (("f-density", "1.225"), ("f-V_min", "1"), ("f-V_max", "110")):
        el = drv.find_element(By.ID, ident)
        el.clear()
        el.send_keys(value)
    drv.find_element(By.ID, "query-submit").click()
    wait.until(EC.presence_of_element_located((By.ID, "query-frequencies")))
    assert "k_theta=" in drv.current_url and "run=1" in drv.current_url  # a GET form: the query is in the URL

    cells = drv.find_elements(By.CSS_SELECTOR, "#query-frequencies tbody tr td:nth-child(2)")
    hz = [float(c.get_attribute("data-value")) for c in cells]
    assert len(hz) == 14 and all(c.is_displayed() for c in cells)
    h = {"X-API-Key": key}
    api = httpx.post(f"{base}/v1/models/{model}/frequencies", headers=h, json={"variation": {"k_theta": k_dec}}).json()
    assert hz == api["frequency_hz"][0]
    basic = httpx.get(f"{base}/v1/models/{model}", headers=h).json()["summary"]["basic_frequencies_hz"]
    # Decoupling softens the store pitch mode (the paper's 13.1 -> 5.2 Hz, Table 1); the
    # example's second mode drops by more than half while the first (wing bending) moves < 2 %.
    assert hz[1] < 0.5 * basic[1] and abs(hz[0] / basic[0] - 1) < 0.02
    q_el = drv.find_element(By.ID, "q-flutter")
    flight = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}
    fl = httpx.post(f"{base}/v1/models/{model}/flutter", headers=h,
                    json={"variation": {"k_theta": k_dec}, "flight": flight}).json()
    assert float(q_el.get_attribute("data-value")) == fl["flutter"]["dynamic_pressure"]
    assert drv.find_elements(By.CSS_SELECTOR, "#query-flutter tbody tr")

    # A stiff pitch spring: no flutter in the default range, but the service finds divergence there,
    # and the page shows it (drawn on the root locus and V-g plots and stated in the results).
    drv.get(f"{base}/models/{model}")
    wait.until(EC.presence_of_element_located((By.ID, "v-k_theta")))
    assert drv.find_element(By.ID, "divergence-note").is_displayed()
    for sel in ("#rl-divergence-1", "#vg-divergence-1-damping"):
        box = drv.execute_script("const r = document.querySelector(arguments[0]).getBoundingClientRect();"
                                 "return [r.width, r.height];", sel)
        assert min(box) > 3, (sel, box)
    field = drv.find_element(By.ID, "v-k_theta")
    field.clear()
    field.send_keys("100.0")
    drv.find_element(By.ID, "query-submit").click()
    wait.until(EC.presence_of_element_located((By.ID, "q-divergence")))
    shown = drv.find_element(By.ID, "q-divergence")
    assert shown.is_displayed() and not drv.find_elements(By.ID, "q-flutter")
    velocity = float(drv.find_element(By.ID, "f-velocity").get_attribute("value"))
    q_max = float(drv.find_element(By.ID, "f-q_max").get_attribute("value"))
    fl = httpx.post(f"{base}/v1/models/{model}/flutter", headers=h, json={
        "variation": {"k_theta": 100.0},
        "flight": {"condition": "nonmatched", "velocity": velocity, "q_range": [0.0, q_max]}}).json()
    assert fl["flutter"] is None and fl["divergence"] is not None
    assert float(shown.get_attribute("data-value")) == fl["divergence"]["dynamic_pressure"]
    assert drv.find_element(By.ID, "divergence-mode").text == f"mode {fl['divergence']['branch']['mode']}"
    _screenshot(drv, tmp_path / "model-divergence.png")

    severe = [e for e in drv.get_log("browser") if e.get("level") == "SEVERE"]
    assert not severe, severe  # e.g. a Content-Security-Policy violation would be logged here
    _screenshot(drv, tmp_path / "model-query.png")
