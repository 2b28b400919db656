"""Read-only HTML pages: sign-in, the model list and a model's page (status, definition,
diagnostics, plots and a query form), rendered from the templates in ``app/templates``.

Everything is rendered on the server as one self-contained document: no
scripts, no external style sheets or fonts, plots inlined as SVG.  The
Content-Security-Policy forbids every fetch except inline styles and
``data:`` images, so even text that slipped through escaping could not run.
The handlers authenticate and pick the template; :mod:`app.services.pages`
gathers the data.

Browsers cannot set the ``X-API-Key`` header on a plain navigation, so signing
in with a key opens a server-side session (:mod:`app.services.sessions`) whose
random token travels in an HttpOnly, SameSite=Strict cookie (Secure over
https); the cookie never carries the key, and sign-out or the key's
revocation ends the session in every API process.  Handlers are plain ``def``: FastAPI runs them in its thread pool,
so the numerics (Eq. 23 sweeps, Eq. 14 root loci) never block the event loop.
"""

from __future__ import annotations

from typing import Any
from urllib.parse import urlsplit

from fastapi import APIRouter, Depends, Form, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from app.api.deps import get_ctx
from app.api.gate import PRINCIPAL
from app.api.stability import heavy
from app.api.templating import templates
from app.errors import FictusError, Unauthorized
from app.services import pages as page_data
from app.services.context import Context
from app.services.sessions import COOKIE, create_session, end_session, resolve_session
from app.services.tenants import Principal, authenticate

router = APIRouter(include_in_schema=False)

CSP = ("default-src 'none'; style-src 'unsafe-inline'; img-src data:; form-action 'self'; "
       "frame-ancestors 'none'; base-uri 'none'")
SECURITY_HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}


def _page(request: Request, template: str, title: str, *, status: int = 200, signed_in: bool = False,
          headers: dict[str, str] | None = None, **context: Any) -> HTMLResponse:
    """Render ``template`` (which extends ``base.html``) with the security headers."""
    hdrs = dict(SECURITY_HEADERS)
    hdrs.update(headers or {})
    context.setdefault("refresh", None)
    return templates.TemplateResponse(request, template, {"title": title, "signed_in": signed_in, **context},
                                      status_code=status, headers=hdrs)


def _safe_next(target: str | None) -> str:
    """Only same-site absolute paths; anything else (``//evil``, ``https://...``) goes to the list."""
    if not target or not target.startswith("/") or target.startswith("//") or "\\" in target:
        return "/models"
    parts = urlsplit(target)
    if parts.scheme or parts.netloc:
        return "/models"
    return target


def _login_page(request: Request, next_url: str, message: str | None = None, *, status: int = 200) -> HTMLResponse:
    headers = {"WWW-Authenticate": "ApiKey"} if status == 401 else None
    return _page(request, "login.html", "Sign in", status=status, headers=headers,
                 next_url=_safe_next(next_url), message=message)


def _error_page(request: Request, status: int, title: str, detail: str, *, signed_in: bool = True) -> HTMLResponse:
    return _page(request, "error.html", title, status=status, signed_in=signed_in, code=status, detail=detail)


def _unauthorized(request: Request, exc: Unauthorized) -> HTMLResponse:
    target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    return _login_page(request, target, str(exc), status=401)


def _principal(request: Request, ctx: Context) -> Principal:
    """The caller of the ``X-API-Key`` header, else of the session cookie."""
    known = request.scope.get("state", {}).get(PRINCIPAL)
    if known is not None:
        return known          # already resolved (and rate-limited) by the gate
    key = request.headers.get("x-api-key")
    if key:
        return authenticate(ctx, key)
    token = request.cookies.get(COOKIE)
    if not token:
        raise Unauthorized("sign in with your API key", field="cookie")
    return resolve_session(ctx, token)


# --------------------------------------------------------------------------- login
@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next: str = "/models") -> HTMLResponse:  # noqa: A002
    return _login_page(request, next)


@router.post("/login", response_class=HTMLResponse)
def login(request: Request, key: str = Form(""), next: str = Form("/models"),  # noqa: A002
          ctx: Context = Depends(get_ctx)) -> Response:
    """Check the key, open a session and keep its token in an HttpOnly, SameSite=Strict cookie; 303 to ``next``.

    Examples
    --------
    ``curl -i -d key=fx_... -d next=/models/md_... http://127.0.0.1:8000/login``
    answers 303 with ``Set-Cookie: fictus_session=fs_...; HttpOnly; SameSite=strict``.
    """
    origin = request.headers.get("origin")
    if origin and origin != "null" and urlsplit(origin).netloc != request.headers.get("host", ""):
        # A cross-site form must not sign the browser in with someone else's key.
        return _error_page(request, 403, "Forbidden", "cross-site sign-in refused", signed_in=False)
    try:
        token, _ = create_session(ctx, key)
    except Unauthorized as exc:
        return _login_page(request, next, str(exc), status=401)
    resp = RedirectResponse(_safe_next(next), status_code=303, headers=SECURITY_HEADERS)
    resp.set_cookie(COOKIE, token, max_age=int(ctx.settings.session_seconds), path="/", httponly=True,
                    samesite="strict", secure=request.url.scheme == "https")
    return resp


@router.post("/logout")
def logout(request: Request, ctx: Context = Depends(get_ctx)) -> Response:
    """End the session everywhere (the token stops working in every API process) and clear the cookie."""
    end_session(ctx, request.cookies.get(COOKIE))
    resp = RedirectResponse("/login", status_code=303, headers=SECURITY_HEADERS)
    resp.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict")
    return resp


# --------------------------------------------------------------------------- pages
@router.get("/models", response_class=HTMLResponse)
def models_page(request: Request, ctx: Context = Depends(get_ctx)) -> HTMLResponse:
    try:
        principal = _principal(request, ctx)
    except Unauthorized as exc:
        return _unauthorized(request, exc)
    return _page(request, "models.html", "Models", signed_in=True,
                 models=page_data.model_list(ctx, principal.tenant_id))


@router.get("/models/{model_id}", response_class=HTMLResponse)
def model_page(model_id: str, request: Request, ctx: Context = Depends(get_ctx)) -> HTMLResponse:
    """Status, definition, diagnostics, plots and the query form of one model.

    Query parameters named like the model's variation parameters give an
    actual case (others keep their basic values, Eq. 8); its frequencies
    (Eq. 23) are tabulated, and with ``flight:condition`` (plus
    ``flight:velocity`` / ``flight:density`` / ``flight:q_min`` ... ``flight:V_max``
    and ``flight:method``) also its flutter and divergence crossings (Eq. 14).
    ``plot:min`` / ``plot:max`` set the range of the first parameter in the plots.

    Examples
    --------
    ``GET /models/md_...?k_theta=16.45&run=1`` with the ``fictus_session`` cookie
    set by ``POST /login`` (or an ``X-API-Key`` header).
    """
    try:
        principal = _principal(request, ctx)
    except Unauthorized as exc:
        return _unauthorized(request, exc)
    try:
        # The page's plots are stability computations: they share the API's compute cap.
        data = heavy(ctx, lambda: page_data.model_page(ctx, principal, model_id, request.query_params))
    except FictusError as exc:
        return _error_page(request, exc.status, exc.title, exc.detail)
    return _page(request, "model.html", signed_in=True, **data)
