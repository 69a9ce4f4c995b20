"""Table output: Parquet (with provenance metadata) or CSV, always written atomically.

The table goes to a temporary file in the destination directory, which is then renamed over
the destination (:mod:`shimmy_cli.io.atomic`): a reader never sees a half-written table, and an
interrupted run leaves the previous file (or none) in place.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shimmy_cli.errors import ConfigError, ShimmyError
from shimmy_cli.io.atomic import atomic_path

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "FORMATS",
    "check_destination",
    "check_name_length",
    "read_metadata",
    "resolve_output",
    "write_table",
]

FORMATS = {".parquet": "parquet", ".csv": "csv"}
METADATA_KEY = b"shimmy"


def resolve_output(path: str | Path, fmt: str | None = None) -> tuple[Path, str]:
    """Check an output path before any work: a known format and an existing directory.

    ``fmt`` (``"parquet"`` or ``"csv"``) overrides the suffix.
    """
    path = Path(path)
    if fmt is None:
        fmt = FORMATS.get(path.suffix.lower())
        if fmt is None:
            raise ConfigError(
                f"{path}: cannot write a table with suffix {path.suffix or '(none)'!r}; "
                "use .parquet or .csv, or give --format parquet|csv"
            )
    elif fmt not in FORMATS.values():
        raise ConfigError(f"--format: unknown table format {fmt!r}; expected parquet or csv")
    elif FORMATS.get(path.suffix.lower(), fmt) != fmt:
        raise ConfigError(
            f"{path}: --format {fmt} would write {fmt.upper()} into a file named "
            f"{path.suffix}; give a matching suffix or leave --format out"
        )
    check_destination(path, "results.parquet")
    return path, fmt


def check_destination(path: Path, example: str) -> None:
    """An output path's directory exists and is writable, the path is no directory, and its
    name leaves room for shimmy's temporary suffixes; ``example`` is a name to suggest."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"{path}: output directory {str(parent)!r} does not exist")
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory; give a file name such as {example}")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"{path}: output directory {str(parent)!r} is not writable")
    check_name_length(path)


#: Characters shimmy adds to an output's name: ``.partial`` for checkpoints, and the
#: ``.<name>.<random>.tmp`` of an atomic write.
_NAME_OVERHEAD = 24


def check_name_length(path: Path) -> None:
    """Refuse a file name that, with what shimmy adds to it, the file system cannot hold."""
    parent = path.parent if str(path.parent) else Path(".")
    try:
        limit = os.pathconf(parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if len(os.fsencode(path.name)) + _NAME_OVERHEAD > limit:
        raise ConfigError(
            f"{path.name[:40]}...: a name of {len(path.name)} characters; with the "
            f"{_NAME_OVERHEAD} shimmy adds for temporary and checkpoint files it must stay within "
            f"{limit}: give a shorter name"
        )


def write_table(frame: pd.DataFrame, path: str | Path, fmt: str, metadata: dict[str, Any]) -> Path:
    """Write ``frame`` (a pandas DataFrame) to ``path`` atomically.

    Parquet files carry ``metadata`` as JSON under the schema key ``shimmy``; CSV files hold
    the same columns.
    """
    path = Path(path)
    with atomic_path(path, "table") as tmp:
        try:
            if fmt == "parquet":
                import pyarrow as pa
                import pyarrow.parquet as pq

                table = pa.Table.from_pandas(frame, preserve_index=False)
                meta = dict(table.schema.metadata or {})
                meta[METADATA_KEY] = json.dumps(metadata, default=str).encode()
                pq.write_table(table.replace_schema_metadata(meta), tmp)
            else:
                frame.to_csv(tmp, index=False)
        except OSError:
            raise
        except Exception as exc:  # pyarrow's own errors, e.g. a column it cannot encode
            raise ShimmyError(
                f"{path}: could not write the table ({type(exc).__name__}: {exc})"
            ) from None
    return path


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The provenance a Parquet table was written with."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    return json.loads(meta[METADATA_KEY]) if METADATA_KEY in meta else {}
