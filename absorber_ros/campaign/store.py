"""A campaign's results directory: the spec, an append-only journal, and the tables.

``DIR/campaign.yaml``  the resolved spec, its fingerprint, the base scenario, the package version and the code
                       that computes the numbers (`provenance.code_identity`: a resume with other code is refused);
``DIR/journal.jsonl``  one JSON row per finished run, flushed after every finished task (a killed
                       campaign loses only the runs in flight; a torn last line is ignored);
``DIR/results.parquet`` and ``DIR/results.csv``  the table, sorted by run, one row per run hash,
                       written when a sweep ends (and by `read_results` from the journal otherwise);
``DIR/sweep.lock``     held (flock) by the sweep writing the directory: a second sweep on it is refused
                       (their journal lines would interleave and both would run the same runs);
``DIR/base_scenario.yaml``  the base scenario every run overrides (`set` applied), as a scenario file: what the
                       report's reproduce commands load once the base named in the spec no longer gives it.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections import Counter
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

import yaml

from .. import __version__
from ..provenance import code_identity
from .spec import CampaignError, CampaignSpec

SPEC_FILE = "campaign.yaml"
JOURNAL = "journal.jsonl"
PARQUET = "results.parquet"
CSV = "results.csv"
LOCK = "sweep.lock"
BASE_FILE = "base_scenario.yaml"
CHUNK_ROWS = 20_000
"""Rows converted to Arrow at a time when the journal becomes a table (bounds the parent's memory)."""


def _pa() -> Any:
    try:
        import pyarrow
    except ImportError as exc:  # pragma: no cover - the `campaign` extra installs it
        raise CampaignError("", "campaign results need pyarrow: pip install 'absorber_ros[campaign]'") from exc
    return pyarrow


class ResultStore:
    """Open (or create) a results directory for `spec`; refuses one that holds a different campaign."""

    def __init__(self, out: str | Path, spec: CampaignSpec, resume: bool, retry_errors: bool = False) -> None:
        self.dir = Path(out)
        self.spec = spec
        self.retry_errors = retry_errors
        self._fh: TextIO | None = None
        self._lock: TextIO | None = None
        self.done: set[str] = set()
        """The hashes of the runs the journal holds when the store opens (read once: `--resume` skips them), less
        those whose row is an error with `retry_errors`."""
        meta = self.dir / SPEC_FILE
        if self.dir.exists() and not self.dir.is_dir():
            raise CampaignError("--out", f"{self.dir} is a file, not a directory; choose a directory")
        if self.dir.exists() and not meta.is_file() and _foreign(self.dir) and not resume:
            raise CampaignError("--out", f"{self.dir} is not empty and holds no campaign; choose another directory")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._take_lock()
        except OSError as exc:
            raise CampaignError("--out", f"cannot write the results directory {self.dir}: {exc.strerror or exc}") \
                from exc
        try:
            self._open(meta, resume)
        except BaseException:
            self.release()
            raise

    def _take_lock(self) -> None:
        """`LOCK`, exclusively, for as long as this store writes the directory (the system drops it when the
        process dies, so a killed sweep's directory can be resumed at once)."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return
        fh = open(self.dir / LOCK, "a+")  # noqa: SIM115 - closed in release()
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            holder = fh.read().strip() or "?"
            fh.close()
            raise CampaignError("--out", f"{self.dir} is in use by another sweep (process {holder}); wait for it to "
                                         "end, or stop it and rerun with --resume") from None
        fh.truncate(0)
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        self._lock = fh

    def release(self) -> None:
        """Close the journal and give up the directory."""
        self.close()
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _open(self, meta: Path, resume: bool) -> None:
        fp = self.spec.fingerprint()
        spec = self.spec
        if resume and not meta.is_file():  # a mistyped --out would otherwise start over unremarked
            print(f"absorber sweep: {self.dir} holds no campaign to resume: starting it there", file=sys.stderr)
        if meta.is_file():
            old = _spec_doc(meta, "--out", "the campaign it holds cannot be checked against this spec: restore "
                                           "the file, or run into another directory")
            if old.get("fingerprint") != fp:
                raise CampaignError("--out", f"{self.dir} holds a different campaign ({old.get('name', '?')!r}, "
                                             f"fingerprint {old.get('fingerprint')}); choose another directory")
            failed = {r["hash"]: bool(r.get("error")) for r in iter_journal(self.dir, warn=resume)}
            rows = len(failed)
            self.done = {h for h, e in failed.items() if not (e and self.retry_errors)}
            if not resume and rows > 0:
                raise CampaignError("--out", f"{self.dir} already holds results of this campaign; pass --resume "
                                             "to continue it, or remove the directory to start over")
            was, now = old.get("code", old.get("version")), code_identity() if "code" in old else __version__
            if rows > 0 and was != now:
                raise CampaignError("--out", f"{self.dir} holds {rows} results of absorber_ros {was}, this is {now}: "
                                             "resuming would mix two codes' numbers in one table; run it into "
                                             "another directory")
        doc = {"name": spec.name, "fingerprint": fp, "version": __version__, "code": code_identity(),
               "runs": spec.n_runs, "campaign": spec.resolved(), "base_scenario": spec.base_data}
        for path, data in ((self.dir / BASE_FILE, spec.base_data), (meta, doc)):
            tmp = path.with_suffix(".tmp")
            tmp.write_text(yaml.safe_dump(data, sort_keys=False))
            os.replace(tmp, path)

    @property
    def journal(self) -> Path:
        return self.dir / JOURNAL

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        """Append finished rows and flush them to disk."""
        if self._fh is None:
            self._trim_torn_line()
            self._fh = open(self.journal, "a")  # noqa: SIM115 - closed in close()
        try:
            self._fh.write("".join(json.dumps(r, allow_nan=False) + "\n" for r in rows))
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError as exc:  # a full disk, say: what was written stays, a torn last line is cut on --resume
            self.close()
            raise CampaignError("--out", f"cannot write to {self.journal} ({exc.strerror or exc}); the runs "
                                         "written before are kept: make room and rerun with --resume") from exc

    def _trim_torn_line(self) -> None:
        """A SIGKILL during a write can leave a partial last line: cut it before appending."""
        p = self.journal
        if not p.is_file() or p.stat().st_size == 0:
            return
        with open(p, "rb+") as fh:
            data = fh.read()
            if not data.endswith(b"\n"):
                fh.truncate(data.rfind(b"\n") + 1)

    def close(self) -> None:
        """Close the journal; a failing close (its last write did not fit either) loses only that write."""
        fh, self._fh = self._fh, None
        if fh is not None:
            with contextlib.suppress(OSError):
                fh.close()

    def finish(self) -> Any:
        """Write results.parquet and results.csv from the journal; returns the table."""
        self.close()
        table = journal_table(self.dir, warn=False)  # what is skipped was reported when the sweep began
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        fp = self.spec.fingerprint().encode()
        stamped = table.replace_schema_metadata({**(table.schema.metadata or {}), FINGERPRINT_KEY: fp})
        for name, write in ((PARQUET, lambda f: pq.write_table(stamped, f)),
                            (CSV, lambda f: pacsv.write_csv(_flat_for_csv(table), f))):
            tmp = self.dir / (name + ".tmp")
            try:
                write(tmp)
                os.replace(tmp, self.dir / name)
            except OSError as exc:
                with contextlib.suppress(OSError):
                    tmp.unlink(missing_ok=True)
                raise CampaignError("--out", f"cannot write {self.dir / name} ({exc.strerror or exc}); every run is "
                                             "in the journal: make room and rerun with --resume, which writes "
                                             "the tables") from exc
        return table


FINGERPRINT_KEY = b"absorber_campaign_fingerprint"
"""results.parquet's schema metadata: the fingerprint of the campaign that wrote it (campaign.yaml's)."""


def check_table(table: Any, doc: dict[str, Any], path: Path) -> None:
    """`table` (read from `path`) is the campaign of `doc` (its campaign.yaml), else a `CampaignError` naming what does
    not match: the fingerprint the sweep stamped into it, or, for a table without one, its columns, strategies and run
    numbers against the spec's."""
    meta = table.schema.metadata or {}
    fp = meta.get(FINGERPRINT_KEY)
    then = (f"it was not written by this directory's sweep: remove it (the sweep rewrites it from {JOURNAL} with "
            "--resume)")
    if fp is not None:
        if fp.decode(errors="replace") != str(doc.get("fingerprint")):
            raise CampaignError("DIR", f"{path} holds the results of another campaign (fingerprint "
                                       f"{fp.decode(errors='replace')}, {SPEC_FILE} says {doc.get('fingerprint')}); "
                                       f"{then}")
        return
    spec = doc.get("campaign") or {}
    names = set(table.column_names)
    need = ["run", "hash", "strategy", *(spec.get("axes") or {})]
    missing = [c for c in need if c not in names]
    if missing:
        raise CampaignError("DIR", f"{path} has no column {', '.join(f'`{c}`' for c in missing)} that {SPEC_FILE}'s "
                                   f"campaign has; {then}")
    strategies = set(spec.get("strategies") or ())
    odd = sorted({str(s) for s in table.column("strategy").to_pylist()} - {str(s) for s in strategies})
    if odd:
        raise CampaignError("DIR", f"{path} holds runs of strategies {', '.join(odd)}, which {SPEC_FILE}'s campaign "
                                   f"does not run ({', '.join(sorted(strategies))}); {then}")
    runs = doc.get("runs")
    if isinstance(runs, int) and table.num_rows:
        top = max((r for r in table.column("run").to_pylist() if isinstance(r, int)), default=-1)
        if top >= runs or table.num_rows > runs:
            raise CampaignError("DIR", f"{path} holds {table.num_rows} rows up to run {top}, but {SPEC_FILE}'s "
                                       f"campaign has {runs} runs; {then}")


def _foreign(d: Path) -> bool:
    """Whether `d` holds anything besides a sweep's lock."""
    return any(p.name != LOCK for p in d.iterdir())


def _flat_for_csv(table: Any) -> Any:
    """CSV holds scalars only: list or mapping columns (an axis over pulses, say) become JSON text."""
    pa = _pa()
    for i, f in enumerate(table.schema):
        if pa.types.is_nested(f.type):
            text = [None if v is None else json.dumps(v) for v in table.column(i).to_pylist()]
            table = table.set_column(i, f.name, pa.array(text, type=pa.string()))
    return table


def iter_journal(out: str | Path, warn: bool = True) -> Iterator[dict[str, Any]]:
    """The journal's rows; a torn last line (killed mid-write) is skipped, and so is a line that is not a
    row (damaged by hand or by the disk): its run counts as not done, so `--resume` runs it again. `warn`:
    say so on stderr, with the line numbers."""
    p = Path(out) / JOURNAL
    if not p.is_file():
        return
    bad: list[int] = []
    with open(p, encoding="utf-8", errors="replace") as fh:
        for i, line in enumerate(fh, 1):
            if not line.endswith("\n"):
                break
            try:
                row = json.loads(line)
            except ValueError:
                row = None
            if not _is_row(row):
                bad.append(i)
                continue
            yield row
    if bad and warn:
        print(f"absorber sweep: {p}: {len(bad)} line(s) are not result rows and were skipped (line "
              f"{', '.join(map(str, bad[:10]))}{', ...' if len(bad) > 10 else ''}); --resume runs those runs again",
              file=sys.stderr)


def _is_row(row: Any) -> bool:
    """Whether a journal line's JSON is a result row: its run index, hash, strategy and error of their types."""
    return (isinstance(row, dict) and isinstance(row.get("hash"), str) and type(row.get("run")) is int
            and row["run"] >= 0 and isinstance(row.get("strategy"), str)
            and isinstance(row.get("error", None), (str, type(None))))


def _family(v: Any) -> str:
    return ("a number" if isinstance(v, (int, float)) and not isinstance(v, bool) else
            {bool: "true/false", str: "text", list: "a list", dict: "a mapping"}.get(type(v), type(v).__name__))


LEADING = ("run", "hash")
TRAILING = ("tuned_area", "wall_s", "cpu_s", "error")


def journal_table(out: str | Path, warn: bool = True) -> Any:
    """The journal as one Arrow table: one row per run hash (its last: a run again with ``--retry-errors``),
    sorted by run index (`warn`: as in `iter_journal`)."""
    pa = _pa()
    tables = []
    seen: set[str] = set()
    newer: dict[str, dict[str, Any]] = {}
    """The last row of each run the journal holds more than once (few: only runs again after an error)."""
    chunk: list[dict[str, Any]] = []
    order: dict[str, None] = {}
    def arrow(rows: list[dict[str, Any]]) -> Any:
        """`rows` as a table of every key any of them has (`from_pylist` alone keeps the first row's keys
        only: an error row first would drop every summary column of the chunk)."""
        keys = list(dict.fromkeys(k for r in rows for k in r))
        try:
            return pa.Table.from_pydict({k: [r.get(k) for r in rows] for k in keys})
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            for k in keys:
                values = [r.get(k) for r in rows]
                try:
                    pa.array(values)
                except (pa.ArrowInvalid, pa.ArrowTypeError):
                    common = Counter(_family(v) for v in values if v is not None).most_common(1)[0][0]
                    odd = next(r for r in rows if r.get(k) is not None and _family(r[k]) != common)
                    raise CampaignError("DIR", f"{Path(out) / JOURNAL}: the row of run {odd['run']} (hash "
                                               f"{odd['hash']}) holds {odd[k]!r} in `{k}`, where the other rows hold "
                                               f"{common}: a damaged line; correct it, or delete it and rerun with "
                                               "--resume, which runs that run again") from None
            raise

    for row in iter_journal(out, warn):
        for k in row:
            order.setdefault(k, None)
        if row["hash"] in seen:
            newer[row["hash"]] = row
            continue
        seen.add(row["hash"])
        chunk.append(row)
        if len(chunk) >= CHUNK_ROWS:
            tables.append(arrow(chunk))
            chunk = []
    if chunk or not tables:
        tables.append(arrow(chunk))
    if newer:
        import pyarrow.compute as pc

        again = pa.array(list(newer), type=pa.string())
        tables = [t.filter(pc.invert(pc.is_in(t.column("hash"), value_set=again))) for t in tables]
        tables.append(arrow(list(newer.values())))
    cols = [k for k in order if k not in TRAILING] + [k for k in TRAILING if k in order]
    full = []
    for t in tables:
        missing = [c for c in cols if c not in t.column_names]
        for c in missing:
            t = t.append_column(c, pa.nulls(t.num_rows))
        full.append(t.select(cols))
    table = pa.concat_tables(full, promote_options="permissive") if len(full) > 1 else full[0]
    if table.num_rows and "run" in table.column_names:
        table = table.sort_by("run")
    return table


def read_results(out: str | Path) -> Any:
    """A results directory's table (pyarrow.Table; `.to_pandas()`, `polars.from_arrow(...)`).

    Reads results.parquet when the sweep finished (the journal when that file is damaged), else the journal of a
    killed or running one."""
    d = Path(out)
    _regular_or_absent(d / SPEC_FILE)
    if not (d / SPEC_FILE).is_file():
        raise CampaignError("DIR", f"{d} holds no campaign ({SPEC_FILE} is missing)")
    pq_path = d / PARQUET
    j = d / JOURNAL
    _regular_or_absent(pq_path)
    _regular_or_absent(j)
    if pq_path.is_file() and (not j.is_file() or pq_path.stat().st_mtime >= j.stat().st_mtime):
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(pq_path)
        except (OSError, _pa().ArrowException) as exc:
            if not j.is_file():
                raise CampaignError("DIR", f"{pq_path} is not a readable Parquet file ({exc}) and there is no "
                                           f"{JOURNAL} to rebuild it from") from exc
            print(f"absorber sweep: {pq_path} is not a readable Parquet file ({exc}); the table is rebuilt from "
                  f"{JOURNAL}", file=sys.stderr)
        else:
            check_table(table, read_spec_doc(d), pq_path)
            return table
    return journal_table(d)


def _regular_or_absent(p: Path) -> None:
    """A results directory's file is a regular file or not there: a FIFO or a device in its place is refused at once
    (reading it would block or never end; `paths.check_input_file`)."""
    from ..paths import InputPathError, check_input_file

    if os.path.lexists(p):
        try:
            check_input_file(p, "DIR's")
        except InputPathError as exc:
            if not os.path.exists(p):  # a dangling link: the same as absent
                return
            raise CampaignError("DIR", str(exc)) from None


def read_spec_doc(out: str | Path) -> dict[str, Any]:
    """``DIR/campaign.yaml`` as a mapping."""
    p = Path(out) / SPEC_FILE
    _regular_or_absent(p)
    if not p.is_file():
        raise CampaignError("DIR", f"{Path(out)} holds no campaign ({SPEC_FILE} is missing)")
    return _spec_doc(p, "DIR", "restore it: the sweep writes it as it starts")


def _spec_doc(p: Path, key: str, then: str) -> dict[str, Any]:
    """``campaign.yaml`` at `p` as a mapping; refused (`key`, and what to do: `then`) when it is damaged."""
    try:
        doc = yaml.safe_load(p.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc).splitlines()[0]
        raise CampaignError(key, f"{p} cannot be read as a campaign ({type(exc).__name__}: {reason}); {then}") \
            from None
    if not isinstance(doc, dict) or "fingerprint" not in doc:
        raise CampaignError(key, f"{p} is not a sweep's {SPEC_FILE} (no mapping with a fingerprint); {then}")
    return doc
