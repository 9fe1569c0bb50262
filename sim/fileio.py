"""Atomic file writes: write to a temporary file beside the target, then rename.

An interrupted run therefore never leaves a half-written file; at worst a stale ``.tmp-*`` file. The file gets the
permissions an ordinary ``open()`` would give it (0666 minus the umask), not the temporary file's private 0600.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_write_bytes(path, data: bytes) -> Path:
    def write(tmp):
        with open(tmp, "wb") as f:
            f.write(data)
    return atomic_writer(path, write)


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _umask() -> int:
    # The only way to read the umask is to set it; set it straight back.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_writer(path, write) -> Path:
    """Call ``write(tmp_path)`` (e.g. ``np.savez``, ``fig.savefig``) on a temporary path, then rename to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".tmp-{path.stem}-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_table(table: dict, columns: list[str], folder, stem: str) -> list[Path]:
    """``folder/stem.csv`` (floats as their shortest round-trip text, NaN and None as empty cells) and, when pyarrow
    is installed, ``folder/stem.parquet``. ``table``: column name -> values (one per row, every column as long);
    ``columns``: which, in order. Returns the files written."""
    import csv
    import io
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in zip(*(table[c] for c in columns)):
        w.writerow([_csv_cell(v) for v in row])
    files = [atomic_write_text(Path(folder) / f"{stem}.csv", buf.getvalue())]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return files
    arrays = {}
    for c in columns:
        values = [_parquet_cell(v) for v in table[c]]
        try:
            arrays[c] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):      # mixed types (a grid over strings and numbers)
            arrays[c] = pa.array([None if x is None else str(x) for x in values])
    files.append(atomic_writer(Path(folder) / f"{stem}.parquet", lambda tmp: pq.write_table(pa.table(arrays), tmp)))
    return files


def _csv_cell(v) -> str:
    import json
    import math
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def _parquet_cell(v):
    import json
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return v
