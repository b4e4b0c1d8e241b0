"""JSON round trips of the (nested, frozen) config dataclasses; no training imports, so that
exported policies and eval.py can read the env config a policy was trained with."""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path


def to_json(obj):
    """A config as plain JSON data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_json(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_json(x) for x in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def from_json(cls, data):
    """Rebuild a (nested) config dataclass from :func:`to_json` output; names a bad key."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {sorted(unknown)}")
    return cls(**{k: _value(hints[k], v) for k, v in data.items()})


def _value(tp, v):
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if v is None:
        return None
    if origin in (typing.Union, types.UnionType):
        return _value(next(a for a in args if a is not type(None)), v)
    if dataclasses.is_dataclass(tp):
        return from_json(tp, v)
    if origin is tuple:
        inner = args[0] if args else None
        return tuple(_value(inner, x) if inner not in (None, Ellipsis) else x for x in v)
    if tp is Path:
        return Path(v)
    return v


def read_format_json(meta_path: Path, params_path: Path, fmt: str, error: type[Exception],
                     missing: str) -> dict:
    """The JSON beside a params file (an exported policy, a learner snapshot), checked to exist,
    to parse and to be of format ``fmt``; each failure is ``error`` naming the file (``missing``
    ends the message of an absent one)."""
    import json  # noqa: PLC0415  (this module is otherwise free of I/O)

    for path in (meta_path, params_path):
        if not path.is_file():
            raise error(f"{path} is missing: {missing}")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise error(f"{meta_path} is not valid JSON: {err}") from err
    if meta.get("format") != fmt:
        raise error(f"{meta_path}: format {meta.get('format')!r}, expected {fmt!r}")
    return meta
