"""Files masac writes, each atomically: the file at its path is the old one or the complete new
one, never a part (a crash, Ctrl-C or a full disk while writing leaves the old file as it was,
and no temporary file beside it).

Every writer of the package goes through :func:`atomic_write`: the CSV and Markdown tables
(:func:`write_csv_atomic`, :func:`write_text_atomic`), ``run.json`` and ``config.toml``, the
PNG figures, the episode videos and the exported policies. The new content is written to a
temporary file in the same folder (so the rename cannot cross file systems), which is then
renamed over the path (``os.replace``: atomic on POSIX and Windows).
"""

from __future__ import annotations

import csv
import io
import os
import secrets
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from masac.errors import InvalidValueError

__all__ = ["atomic_write", "write_text_atomic", "write_csv_atomic"]


def _temporary_beside(path: Path) -> Path:
    """A new empty file in ``path``'s folder, hidden, with ``path``'s suffix (writers such as
    matplotlib, imageio and ONNX pick the format from it), made with the permissions a plain
    ``open`` would give (the umask's, not ``mkstemp``'s private 0600)."""
    while True:
        tmp = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.partial{path.suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue


def atomic_write(path: str | os.PathLike, content: str | bytes | Callable[[Path], Any]) -> Path:
    """Writes ``content`` to ``path`` atomically and returns the path (its folders are made).

    ``content`` is text (written as UTF-8, line ends as they are), bytes, or a function that
    writes the file at the path it is given (``lambda tmp: fig.savefig(tmp)``): the path of a
    temporary file beside ``path``, with the same suffix. Whatever it raises, the temporary
    file is removed, ``path`` is left as it was, and the exception goes on."""
    path = Path(path)
    if not (isinstance(content, str | bytes) or callable(content)):
        raise InvalidValueError(
            f"content: expected text, bytes or a function writing a path, got {type(content).__name__}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_beside(path)
    try:
        if isinstance(content, str):
            with open(tmp, "w", encoding="utf-8", newline="") as f:
                f.write(content)
        elif isinstance(content, bytes):
            tmp.write_bytes(content)
        else:
            content(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Writes ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    return atomic_write(path, text)


def write_csv_atomic(path: str | os.PathLike, rows: Iterable[Mapping[str, Any]]) -> Path:
    """Writes dict rows as CSV atomically (:func:`atomic_write`): one column per key, in the
    order the keys first appear."""
    rows = list(rows)
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    return atomic_write(path, text.getvalue())
