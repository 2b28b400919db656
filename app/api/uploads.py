"""Uploads: spooling files to the blob store's temporary directory, and the stored-or-deduplicated answer."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fastapi import Response, UploadFile

from app.errors import InvalidInput
from app.services.context import Context


@contextmanager
def spooled(ctx: Context, upload: UploadFile | None, field: str, *, required: bool = True) -> Iterator[Path | None]:
    """Copy an upload to a temporary file that is always removed afterwards."""
    if upload is None or (upload.filename == "" and upload.size in (0, None)):
        if required:
            raise InvalidInput("file is required", field=field)
        yield None
        return
    fd, name = tempfile.mkstemp(dir=ctx.blobs.tmp_dir(), prefix="upload-")
    try:
        with os.fdopen(fd, "wb") as out:
            upload.file.seek(0)
            shutil.copyfileobj(upload.file, out, length=1 << 20)
        if os.path.getsize(name) == 0:
            raise InvalidInput("file is empty", field=field)
        yield Path(name)
    finally:
        try:
            os.unlink(name)
        except FileNotFoundError:
            pass


def stored(response: Response, created: bool, body: dict[str, Any]) -> dict[str, Any]:
    """The answer to an upload: 201 for a new row, 200 when identical content and metadata were already stored."""
    if not created:
        response.status_code = 200
    return body
