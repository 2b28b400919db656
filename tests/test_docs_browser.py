"""/docs and /redoc in a headless Chromium with no network beyond the server itself.

Every host but 127.0.0.1 resolves to nothing and every other request goes to a
dead proxy, so a page that needs a CDN stays blank.  Against a live
``python -m app serve``: Swagger UI renders the document, "Authorize" takes
the local key, and "Try it out" on GET /v1/models/{model_id} runs with the
prefilled example identifier (the seeded example model) and shows the 200
answer.  Every resource the page loaded came from the server; ReDoc renders
from the same bundle.
"""

from __future__ import annotations

import pytest

from tests.helpers import embedded_server
from tests.test_pages_browser import chrome_driver

OFFLINE_FLAGS = ("--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1", "--proxy-server=http://127.0.0.1:9",
                 "--proxy-bypass-list=127.0.0.1")


@pytest.fixture
def server(tmp_path):  # noqa: ANN001, ANN201
    with embedded_server(tmp_path) as (base, key, model, _text):
        yield base, key, model


@pytest.fixture
def offline_browser(tmp_path, monkeypatch):  # noqa: ANN001, ANN201
    with chrome_driver(tmp_path, monkeypatch, OFFLINE_FLAGS) as drv:
        yield drv


CDN = "https://cdn.jsdelivr.net/npm/swagger-ui-dist@5/swagger-ui.css"
FETCH = """const done = arguments[arguments.length - 1];
fetch(arguments[0], {mode: 'no-cors'}).then(() => done('reached'), () => done('blocked'));"""


def _resources(drv) -> list[str]:  # noqa: ANN001
    """What the page loaded, less the probe above."""
    return [u for u in drv.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
            if u != CDN]


def test_docs_render_and_try_it_out_works_offline(server, offline_browser, tmp_path) -> None:  # noqa: ANN001
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as EC
    from selenium.webdriver.support.ui import WebDriverWait

    base, key, model = server
    drv = offline_browser
    wait = WebDriverWait(drv, 60, poll_frequency=0.25)
    drv.get(f"{base}/docs")
    # The network is really off: a CDN is unreachable from this browser.
    drv.set_script_timeout(30)
    assert drv.execute_async_script(FETCH, CDN) == "blocked"
    wait.until(EC.presence_of_element_located((By.CSS_SELECTOR, ".swagger-ui .info .title")))
    assert "Fictus" in drv.find_element(By.CSS_SELECTOR, ".swagger-ui .info .title").text
    assert len(drv.find_elements(By.CSS_SELECTOR, ".opblock")) >= 25

    # Authorize with the local key.
    drv.find_element(By.CSS_SELECTOR, "button.authorize").click()
    field = wait.until(EC.visibility_of_element_located((By.CSS_SELECTOR, ".modal-ux input[type=text], "
                                                                          ".modal-ux input[type=password]")))
    field.send_keys(key)
    drv.find_element(By.CSS_SELECTOR, ".modal-ux .auth-btn-wrapper button.authorize").click()
    drv.find_element(By.CSS_SELECTOR, ".modal-ux button.btn-done").click()

    # Try it out: the model's status, with the example identifier Swagger UI prefills.
    op = drv.find_element(By.CSS_SELECTOR, "#operations-models-get_model_v1_models__model_id__get")
    op.find_element(By.CSS_SELECTOR, ".opblock-summary").click()
    wait.until(lambda d: op.find_elements(By.CSS_SELECTOR, "button.try-out__btn"))
    op.find_element(By.CSS_SELECTOR, "button.try-out__btn").click()
    param = wait.until(lambda d: op.find_element(By.CSS_SELECTOR, "tr[data-param-name=model_id] input"))
    assert param.get_attribute("value") == model
    op.find_element(By.CSS_SELECTOR, "button.execute").click()
    status = wait.until(lambda d: op.find_element(By.CSS_SELECTOR, ".live-responses-table tr.response .response-col_status"))
    wait.until(lambda d: status.text.strip())
    assert status.text.strip().startswith("200"), status.text
    body = op.find_element(By.CSS_SELECTOR, ".live-responses-table tr.response .response-col_description pre").text
    assert f'"id": "{model}"' in body and '"status": "ready"' in body, body[:300]
    drv.save_screenshot(str(tmp_path / "docs.png"))

    loaded = _resources(drv)
    assert any(u.endswith("swagger-ui-bundle.js") for u in loaded), loaded
    assert all(u.startswith(base) for u in loaded), [u for u in loaded if not u.startswith(base)]

    # ReDoc renders from the same bundle directory.
    drv.get(f"{base}/redoc")
    wait.until(EC.presence_of_element_located((By.CSS_SELECTOR, ".api-content h1")))
    assert "Fictus" in drv.find_element(By.CSS_SELECTOR, ".api-content h1").text
    # The one outside reference is the bundle's own "built with Redocly" footer image: decorative, it
    # simply does not appear offline.
    outside = [u for u in _resources(drv) if not u.startswith(base)]
    assert outside in ([], ["https://cdn.redoc.ly/redoc/logo-mini.svg"]), outside
