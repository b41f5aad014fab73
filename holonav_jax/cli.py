"""Typed `key=value` command-line overrides of a dataclass config, through OmegaConf structured configs.

OmegaConf checks every key against the dataclass (unknown keys fail), converts and checks each value
against the field's type (`num_envs=abc` fails) and names the key in its error. Lists are written
OmegaConf-style: `network.scan_channels=[32,64]`. The value of a string setting is kept as typed: YAML
would read `name=no` as False, `name=1e3` as 1000.0 and `planners=@x` as an error.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Sequence

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException


class UsageError(ValueError):
    """Bad command-line input; the message names the key."""


def _to_plain(node: Any) -> Any:
    """OmegaConf turns tuples into lists; give frozen dataclasses their tuples back."""
    if dataclasses.is_dataclass(node):
        return dataclasses.replace(node, **{f.name: _to_plain(getattr(node, f.name)) for f in dataclasses.fields(node)})
    if isinstance(node, list):
        return tuple(_to_plain(x) for x in node)
    return node


def _verbatim_strings(base: Any, args: Sequence[str]) -> list[str]:
    """`args` with the value of every string setting of `base` in YAML double quotes (unless it is quoted
    already), so that OmegaConf keeps the text as typed instead of reading it as YAML."""
    out = []
    for arg in args:
        key, sep, value = arg.partition("=")
        try:
            is_string = isinstance(OmegaConf.select(base, key, default=None), str)
        except OmegaConfBaseException:  # not a key of the schema: OmegaConf's merge names it below
            is_string = False
        quoted = len(value) >= 2 and value[0] == value[-1] and value[0] in "'\""
        out.append(f"{key}={json.dumps(value)}" if sep and is_string and not quoted else arg)
    return out


def parse(schema: type, args: Sequence[str], defaults: dict[str, Any] | Any = None) -> Any:
    """An instance of `schema` with `defaults` and then `args` (`key=value`) applied. `defaults` is a dict
    of dotted keys (a preset) or an instance of `schema` (a saved run's config, its strings as they are)."""
    base = OmegaConf.structured(schema())
    OmegaConf.set_readonly(base, False)
    for arg in args:
        if "=" not in arg:
            raise UsageError(f"argument {arg!r} is not key=value (see --help)")
    args = _verbatim_strings(base, args)
    for arg in args:
        try:  # OmegaConf reads each value as YAML and lets YAML's errors through without the key
            OmegaConf.from_dotlist([arg])
        except yaml.YAMLError as err:
            key, value = arg.split("=", 1)
            reason = str(err).splitlines()[0]
            raise UsageError(f"{key}: cannot read {value!r} ({reason}); a value holding YAML characters such as "
                             f"[ ] , : @ * needs YAML quotes inside the shell's, e.g. {key}=\"'{value}'\"") from None
    try:
        if dataclasses.is_dataclass(defaults):
            base = OmegaConf.merge(base, OmegaConf.structured(defaults))
        elif defaults:
            dotlist = _verbatim_strings(base, [f"{k}={_dotlist_value(v)}" for k, v in defaults.items()])
            base = OmegaConf.merge(base, OmegaConf.from_dotlist(dotlist))
        merged = OmegaConf.merge(base, OmegaConf.from_dotlist(list(args)))
        return _to_plain(OmegaConf.to_object(merged))
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None)
        msg = str(err.msg).splitlines()[0] if getattr(err, "msg", None) else str(err).splitlines()[0]
        if key:
            raise UsageError(f"{key}: {msg}") from None
        raise UsageError(_name_the_argument(base, args) or msg) from None


def _name_the_argument(base: Any, args: Sequence[str]) -> str | None:
    """For an error OmegaConf reports without its key (a bad element of a list): the first argument that
    fails on its own, as 'key: cannot use value' (None if none fails alone)."""
    for arg in args:
        key, value = arg.split("=", 1)
        try:
            OmegaConf.merge(base, OmegaConf.from_dotlist([arg]))
        except OmegaConfBaseException as err:
            reason = str(err).splitlines()[0].replace("Value '$VALUE' of type '$VALUE_TYPE'", "an element")
            return f"{key}: cannot use {value!r} ({reason})"
    return None


def _dotlist_value(v: Any) -> str:
    if isinstance(v, (tuple, list)):
        return "[" + ",".join(str(x) for x in v) + "]"
    return str(v)


def unwritable_folder(path: Path | str) -> str | None:
    """Why outputs cannot go into folder `path` (None if they can): it, or the nearest part of it that
    exists, is a file, or a folder could not be made there (tried, and removed again: permissions alone
    say nothing to root, nor on /proc), or a missing part's name is too long. Checked before heavy work,
    so it fails early."""
    if not str(path):
        return "empty (name a folder; . for the current one)"
    try:
        target = Path(path).absolute()
        probe = target
        while not probe.exists() and probe.parent != probe:
            probe = probe.parent
        if not probe.is_dir():
            return f"{probe} is a file, not a folder"
        longest = os.pathconf(probe, "PC_NAME_MAX")
        for part in target.relative_to(probe).parts:
            if len(part.encode()) > longest:
                return (f"File name too long: {part[:40]}... ({len(part.encode())} bytes; the file system takes "
                        f"{longest})")
    except OSError as err:
        return f"{err.strerror or err}: {err.filename or path}"
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".write-test-", dir=probe))
    except OSError as err:
        return f"no folder can be made in {probe}: {err.strerror or err}"
    return None


def path_is_file(path: Path, key: str) -> bool:
    """`path.is_file()`, with an error naming `key` where the path cannot even be looked at (a name
    longer than the file system takes)."""
    try:
        return path.is_file()
    except OSError as err:
        raise UsageError(f"{key}: {path}: {err.strerror or err}") from None


def to_yaml(cfg: Any) -> str:
    return OmegaConf.to_yaml(OmegaConf.structured(cfg))


def from_yaml(schema: type, text: str) -> Any:
    base = OmegaConf.structured(schema())
    OmegaConf.set_readonly(base, False)
    return _to_plain(OmegaConf.to_object(OmegaConf.merge(base, OmegaConf.create(text))))


def describe(schema: type) -> list[tuple[str, str, Any]]:
    """(dotted key, type name, default) of every leaf of `schema`."""
    rows = []

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                walk(value, f"{prefix}{f.name}.")
            else:
                rows.append((prefix + f.name, type(value).__name__, value))

    walk(schema(), "")
    return rows
