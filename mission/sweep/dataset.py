"""``DIR/runs.parquet``: a sweep's rows as a parquet dataset, one part file per finished chunk.

``DIR/runs.parquet/part-<first run>-<digest of its runs>.parquet`` is written to a temporary
name and renamed when complete, so a killed sweep leaves only whole chunks (those in flight are
lost and run again). ``DIR/sweep.json`` names the sweep whose runs the directory holds (its
digest, the sweep and scenario files, the varied keys); another sweep's directory is refused.
Reading takes every part (columns missing from a part, such as ``diverged.t_s`` of a chunk
where nothing diverged, are null there).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from cpf.errors import ConfigError

DATASET = "runs.parquet"
META = "sweep.json"


def dataset_dir(out: Path) -> Path:
    return Path(out) / DATASET


def open_results(out: Path, meta: dict) -> set[int]:
    """Prepare ``out`` for the sweep described by ``meta`` (``meta["digest"]`` identifies it);
    returns the run indices already there. ConfigError if it holds another sweep's runs or
    cannot be written."""
    out = Path(out)
    try:
        dataset_dir(out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create the results directory "
                          f"({exc.strerror or exc})") from None
    meta_path = out / META
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("digest") != meta["digest"]:
            raise ConfigError(f"--out {out}: holds the runs of another sweep "
                              f"({old.get('sweep', 'unknown')}, digest {old.get('digest')}); "
                              f"choose another directory")
    else:
        _write_atomic(meta_path, (json.dumps(meta, indent=1, default=str) + "\n").encode())
    for stale in dataset_dir(out).glob("*.tmp"):
        stale.unlink(missing_ok=True)        # a part a killed sweep was writing
    return done_runs(out)


def read_meta(out: Path) -> dict:
    try:
        return json.loads((Path(out) / META).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{out}: not a sweep's results directory (no readable {META}: "
                          f"{getattr(exc, 'strerror', None) or exc})") from None


def part_paths(out: Path) -> list[Path]:
    return sorted(dataset_dir(out).glob("part-*.parquet"))


def done_runs(out: Path) -> set[int]:
    """Run indices with a row in the dataset."""
    done: set[int] = set()
    for part in part_paths(out):
        done.update(pq.read_table(part, columns=["run"]).column("run").to_pylist())
    return done


def write_part(out: Path, rows: list[dict]) -> Path:
    """One finished chunk's rows as a part file (atomic: a temporary file renamed)."""
    runs = sorted(r["run"] for r in rows)
    tag = hashlib.sha256(",".join(map(str, runs)).encode()).hexdigest()[:8]
    path = dataset_dir(out) / f"part-{runs[0]:07d}-{tag}.parquet"
    columns = list(dict.fromkeys(k for r in rows for k in r))   # an error row has fewer keys
    table = pa.Table.from_pylist([{k: r.get(k) for k in columns} for r in rows])
    tmp = path.with_suffix(".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def read_rows(out: Path) -> list[dict]:
    """Every row of the dataset, sorted by run index (one per run: a run written twice, by a
    sweep killed between writing a part and noting it, counts once)."""
    parts = [pq.read_table(p) for p in part_paths(out)]
    if not parts:
        return []
    table = pa.concat_tables(parts, promote_options="permissive")
    seen: dict[int, dict] = {}
    for row in table.to_pylist():
        seen.setdefault(row["run"], row)
    return [seen[k] for k in sorted(seen)]


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
