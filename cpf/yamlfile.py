"""Reading a YAML configuration file (scenario, vehicle file) with errors that name the file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cpf.errors import ConfigError

MAX_SCENARIO_FILE_BYTES = 1024**2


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
        return yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = " ".join(str(exc.problem or exc.context or "syntax error").split())
        raise error(f"{what} {path}: not valid YAML{where}: {problem}") from None
    except RecursionError:
        raise error(f"{what} {path}: not valid YAML (nested too deeply)") from None
    except yaml.YAMLError as exc:
        raise error(f"{what} {path}: not valid YAML ({' '.join(str(exc).split())})") from None
