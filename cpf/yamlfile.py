"""Reading a YAML configuration file (scenario, vehicle file) with errors that name the file.

A key given twice in one mapping is an error (PyYAML keeps the last one silently): a second
``duration_s`` further down a file would quietly replace the one the reader sees first.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cpf.errors import ConfigError

MAX_SCENARIO_FILE_BYTES = 1024**2
_MERGE_TAG = "tag:yaml.org,2002:merge"


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.safe_load``'s loader (the pure-Python one: libyaml's overflows the C stack on
    deep nesting, where this one raises RecursionError), refusing a key given twice in one mapping (a ``<<`` merge
    key's entries are not duplicates: the mapping's own keys override them, as YAML says)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:          # an unhashable key: the constructor says so
                    continue
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first at line "
                                    f"{first.start_mark.line + 1})", key_node.start_mark)
        return super().construct_mapping(node, deep)


def load_yaml_text(text: str) -> Any:
    """``yaml.safe_load``, but a key twice in one mapping raises a MarkedYAMLError naming it
    and both lines."""
    return yaml.load(text, Loader=_UniqueKeyLoader)   # noqa: S506 - a safe loader


def read_yaml_file(path: Path, what: str, error: type[Exception] = ConfigError) -> Any:
    """The YAML document of a file; ``error`` in one line naming the file for a file that cannot
    be read, is too large, is not UTF-8 (with the offset), or is not valid YAML (with the line
    and column)."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_SCENARIO_FILE_BYTES + 1)
    except OSError as exc:
        raise error(f"{what} {path}: cannot read ({exc.strerror or exc})") from None
    if len(data) > MAX_SCENARIO_FILE_BYTES:
        raise error(f"{what} {path}: larger than {MAX_SCENARIO_FILE_BYTES // 1024} KiB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                    f"{exc.start})") from None
    try:
        return load_yaml_text(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = " ".join(str(exc.problem or exc.context or "syntax error").split())
        raise error(f"{what} {path}: not valid YAML{where}: {problem}") from None
    except RecursionError:
        raise error(f"{what} {path}: not valid YAML (nested too deeply)") from None
    except yaml.YAMLError as exc:
        raise error(f"{what} {path}: not valid YAML ({' '.join(str(exc).split())})") from None
