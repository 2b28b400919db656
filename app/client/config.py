"""Connection settings of the client: arguments, environment, then the TOML configuration file."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

DEFAULT_URL = "http://127.0.0.1:8000"
DEFAULT_TIMEOUT = 60.0
CONFIG_ENV = "FICTUS_CONFIG"
DEFAULT_CONFIG = Path("~/.config/fictus/config.toml")


def load_config(path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Read the TOML configuration file; an absent default file is an empty config.

    Parameters
    ----------
    path : path, optional
        Explicit file; defaults to ``$FICTUS_CONFIG`` or
        ``~/.config/fictus/config.toml``.  An explicitly named file must exist.

    Examples
    --------
    >>> load_config("/nonexistent/fictus.toml")                  # doctest: +SKIP
    Traceback (most recent call last):
    ValueError: config: /nonexistent/fictus.toml does not exist
    """
    explicit = path is not None or bool(os.environ.get(CONFIG_ENV))
    p = Path(path or os.environ.get(CONFIG_ENV) or DEFAULT_CONFIG).expanduser()
    if not p.is_file():
        if explicit:
            raise ValueError(f"config: {p} does not exist")
        return {}
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config: {p} is not valid TOML: {exc}") from None
    # A [fictus] table is accepted so the file can be shared with other tools.
    return dict(data.get("fictus", data))


def resolve_settings(base_url: str | None = None, api_key: str | None = None,
                     timeout: float | None = None) -> tuple[str, str | None, float]:
    """Combine arguments, environment and configuration file into (url, key, timeout)."""
    cfg: dict[str, Any] = {}
    if base_url is None or api_key is None or timeout is None:
        cfg = load_config()
    url = base_url or os.environ.get("FICTUS_URL") or cfg.get("url") or DEFAULT_URL
    key = api_key or os.environ.get("FICTUS_API_KEY") or cfg.get("api_key")
    t = timeout if timeout is not None else float(cfg.get("timeout", DEFAULT_TIMEOUT))
    if not str(url).startswith(("http://", "https://")):
        raise ValueError(f"base_url: must start with http:// or https://, got {url!r}")
    if not t > 0:
        raise ValueError("timeout: must be > 0")
    return str(url).rstrip("/"), key, t
