"""JSON round trips of the (nested, frozen) config dataclasses; no training imports, so that
exported policies and eval.py can read the env config a policy was trained with."""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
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


@dataclass(frozen=True)
class Format:
    """A file format: its name and the newest version this code writes and reads. A file names
    its format as ``"<name>/<version>"``; a reader accepts that version and every older one
    (each reader says what an older version lacks), and refuses a newer one, naming the fix.
    ``legacy`` maps other spellings that earlier writers used (or ``None``: no format written
    at all) to the version they are."""

    name: str
    version: int
    legacy: dict = field(default_factory=dict)

    @property
    def tag(self) -> str:
        """What this code writes."""
        return f"{self.name}/{self.version}"

    def version_of(self, tag, where, error: type[Exception]) -> int:
        """The version of a file whose format is ``tag``; ``error`` (naming ``where``) for a tag
        of another format or of a version newer than this code reads."""
        if tag in self.legacy:
            return self.legacy[tag]
        name, _, number = str(tag).rpartition("/")
        if name != self.name or not number.isdigit():
            raise error(f"{where}: format {tag!r}, expected {self.tag!r} or an older version")
        if int(number) > self.version:
            raise error(f"{where}: format {tag!r} is newer than this locust-mjx reads ({self.tag}):"
                        " update locust-mjx (git pull, or pip install the newer release)")
        return int(number)


def read_format_json(meta_path: Path, params_path: Path, fmt: Format, error: type[Exception],
                     missing: str) -> tuple[dict, int]:
    """The JSON beside a params file (an exported policy, a learner snapshot) and its format
    version, checked to exist, to parse and to be of ``fmt`` at a version this code reads; each
    failure is ``error`` naming the file (``missing`` ends the message of an absent one)."""
    import json  # noqa: PLC0415  (this module is otherwise free of I/O)

    for path in (meta_path, params_path):
        if not path.is_file():
            raise error(f"{path} is missing: {missing}")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise error(f"{meta_path} is not valid JSON: {err}") from err
    if not isinstance(meta, dict):
        raise error(f"{meta_path} holds a JSON {type(meta).__name__}, not an object")
    return meta, fmt.version_of(meta.get("format"), meta_path, error)
