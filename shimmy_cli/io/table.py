"""Table output: Parquet or CSV, with provenance metadata, always written atomically.

The table goes to a temporary file in the destination directory, which is then renamed over
the destination (:mod:`shimmy_cli.io.atomic`): a reader never sees a half-written table, and an
interrupted run leaves the previous file (or none) in place.

A Parquet table carries its metadata in its schema; a CSV table ``results.csv`` has it in a
sidecar ``results.csv.json`` (:func:`sidecar_path`), written atomically beside it with the
table's SHA-256, so that :func:`read_metadata` gives the same dict for both and knows a
sidecar that no longer describes its table.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shimmy_cli.errors import ConfigError, ShimmyError
from shimmy_cli.io.atomic import atomic_path, is_special, signals_deferred
from shimmy_cli.io.messages import shown_path

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "FORMATS",
    "check_destination",
    "check_name_length",
    "read_metadata",
    "resolve_output",
    "sidecar_path",
    "write_table",
]

FORMATS = {".parquet": "parquet", ".csv": "csv"}
METADATA_KEY = b"shimmy"
#: The key that marks a JSON file as the metadata sidecar of a CSV table, and its version.
SIDECAR_KEY = "shimmy_table_metadata"
SIDECAR_VERSION = 1


def resolve_output(path: str | Path, fmt: str | None = None) -> tuple[Path, str]:
    """Check an output path before any work: a known format and an existing directory.

    ``fmt`` (``"parquet"`` or ``"csv"``) overrides the suffix.
    """
    path = Path(path)
    if fmt is None:
        fmt = FORMATS.get(path.suffix.lower())
        if fmt is None:
            raise ConfigError(
                f"{shown_path(path)}: cannot write a table with suffix {path.suffix or '(none)'!r}; "
                "use .parquet or .csv, or give --format parquet|csv"
            )
    elif fmt not in FORMATS.values():
        raise ConfigError(f"--format: unknown table format {fmt!r}; expected parquet or csv")
    elif FORMATS.get(path.suffix.lower(), fmt) != fmt:
        raise ConfigError(
            f"{shown_path(path)}: --format {fmt} would write {fmt.upper()} into a file named "
            f"{path.suffix}; give a matching suffix or leave --format out"
        )
    check_destination(path, "results.parquet")
    if fmt == "csv":
        _check_sidecar_destination(path)
    return path, fmt


def sidecar_path(path: str | Path) -> Path:
    """The metadata sidecar of a CSV table: ``results.csv`` -> ``results.csv.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def _check_sidecar_destination(table: Path) -> None:
    """The sidecar may replace only a sidecar shimmy wrote (or nothing)."""
    side = sidecar_path(table)
    if side.is_symlink() or (side.exists() and not side.is_file()):
        raise ConfigError(
            f"{table}: its metadata goes to {side}, which is not a regular file; move it or "
            "give another -o"
        )
    if side.exists() and _load_sidecar(side) is None:
        raise ConfigError(
            f"{table}: its metadata goes to {side}, which exists and was not made by shimmy; "
            "move it or give another -o"
        )


def check_destination(path: Path, example: str) -> None:
    """An output path's directory exists and is writable, the path is no directory, device,
    FIFO or socket (an output replaces its file: /dev/null would become a table), and its
    name leaves room for shimmy's temporary suffixes; ``example`` is a name to suggest."""
    check_name_length(path)  # first: past the file system's limit, every look at it fails
    parent = path.parent if str(path.parent) else Path(".")
    try:
        if not parent.is_dir():
            raise ConfigError(
                f"{shown_path(path)}: output directory {str(parent)!r} does not exist"
            )
        if path.is_dir():
            raise ConfigError(
                f"{shown_path(path)}: is a directory; give a file name such as {example}"
            )
        if is_special(path):
            raise ConfigError(
                f"{shown_path(path)}: not a regular file (a device, FIFO or socket), which an "
                f"output would replace; give a file name such as {example}"
            )
        if not os.access(parent, os.W_OK):
            raise ConfigError(
                f"{shown_path(path)}: output directory {str(parent)!r} is not writable"
            )
    except OSError as exc:  # a path component too long, a loop of links...
        raise ConfigError(
            f"{shown_path(path)}: cannot write there ({exc.strerror or exc})"
        ) from None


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
    for part in parent.parts:
        if len(os.fsencode(part)) > limit:
            raise ConfigError(
                f"{path.name[:40]}: its directory name {part[:40]}... has more than {limit} "
                "bytes, the file system's limit: give a shorter path"
            )
    if len(os.fsencode(path.name)) + _NAME_OVERHEAD > limit:
        raise ConfigError(
            f"{path.name[:40]}...: a name of {len(path.name)} characters; with the "
            f"{_NAME_OVERHEAD} shimmy adds for temporary and checkpoint files it must stay within "
            f"{limit}: give a shorter name"
        )


def write_table(frame: pd.DataFrame, path: str | Path, fmt: str, metadata: dict[str, Any]) -> Path:
    """Write ``frame`` (a pandas DataFrame) and its metadata to ``path`` atomically.

    Parameters
    ----------
    frame : pandas.DataFrame
        The table.
    path : str or Path
        Destination; its directory must exist.
    fmt : {"parquet", "csv"}
        The format.
    metadata : dict
        Provenance, JSON-ready (anything else is written as its ``str``). Parquet files carry
        it under the schema key ``shimmy``; a CSV table gets the sidecar
        :func:`sidecar_path` with it and the table's SHA-256. The sidecar is complete before
        the table is renamed into place, and both renames happen with signals held.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ShimmyError
        The table or its sidecar could not be written; nothing new is left at ``path``.
    """
    path = Path(path)
    with signals_deferred(), atomic_path(path, "table") as tmp:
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
                f"{shown_path(path)}: could not write the table ({type(exc).__name__}: {exc})"
            ) from None
        if fmt == "csv":
            sidecar = {
                SIDECAR_KEY: SIDECAR_VERSION,
                "table": path.name,
                "table_sha256": _sha256(tmp),
                "metadata": metadata,
            }
            with atomic_path(sidecar_path(path), "table's metadata") as side:
                side.write_text(json.dumps(sidecar, default=str, indent=1), encoding="utf-8")
    return path


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _load_sidecar(path: Path) -> dict[str, Any] | None:
    """A sidecar's content, or None if ``path`` is not one shimmy wrote."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(64 * 1024 * 1024 + 1)
        data = json.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or data.get(SIDECAR_KEY) != SIDECAR_VERSION:
        return None
    if not isinstance(data.get("metadata"), dict) or not isinstance(data.get("table_sha256"), str):
        return None
    return data


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The provenance a table was written with (:func:`write_table`'s ``metadata``).

    Parameters
    ----------
    path : str or Path
        A Parquet table, or a CSV table (its metadata is read from :func:`sidecar_path`).

    Returns
    -------
    dict
        The metadata; empty for a table without any (a Parquet file another program wrote,
        a CSV without its sidecar).

    Raises
    ------
    ConfigError
        A CSV's sidecar that shimmy did not write or cannot read, or that describes another
        table (the CSV changed after shimmy wrote it: its SHA-256 differs), or metadata that
        is not a JSON object.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":
        side = sidecar_path(path)
        if not side.exists():
            return {}
        data = _load_sidecar(side)
        if data is None:
            raise ConfigError(
                f"{side}: not a metadata sidecar shimmy wrote (or unreadable); move it away to "
                f"use {path.name} without its provenance"
            )
        if data["table_sha256"] != _sha256(path):
            raise ConfigError(
                f"{side}: describes another version of {path.name} (the table changed after "
                "shimmy wrote it: its SHA-256 differs); write the table again, or move the "
                "sidecar away to use the table without its provenance"
            )
        metadata = data["metadata"]
    else:
        import pyarrow.parquet as pq

        meta = pq.read_schema(path).metadata or {}
        metadata = json.loads(meta[METADATA_KEY]) if METADATA_KEY in meta else {}
    if not isinstance(metadata, dict):  # JSON, but edited into a list or a number
        raise ConfigError(
            f"{shown_path(path)}: its shimmy metadata is a JSON {type(metadata).__name__}, "
            "expected an object (a table shimmy wrote has one)"
        )
    return metadata
