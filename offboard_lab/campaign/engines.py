"""Where a campaign's runs are flown, where their rows go, and the progress line.

* :func:`run_local`: local processes, a :class:`concurrent.futures.ProcessPoolExecutor` of
  ``jobs`` workers fed chunks of up to 8 runs, shrinking towards the end (a few chunks in
  flight, so Ctrl-C stops quickly);
  the workers ignore SIGINT and are stopped by their PIDs when the campaign is interrupted.
* :func:`run_ray`: a Ray cluster (``address`` "auto" or HOST:PORT) or a local Ray instance;
  runs go in batches of ``max(1, n / (4 cpus))`` so that scheduling does not dominate.
* :class:`ResultsStore`: ``results.csv``, a row appended and flushed as each chunk
  finishes (an interrupted campaign keeps every finished run), and ``campaign.json``, the
  campaign's hash: a re-run with the same ``--out`` resumes where it stopped and refuses a
  different campaign.
* :class:`Progress`: a plain-text bar with ETA on stderr.

Both engines call the same :func:`offboard_lab.campaign.runner.run_row` on the same runs,
so they give the same rows (timing columns aside).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import importlib
import io
import json
import math
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, TextIO

from offboard_lab.campaign.runner import run_row
from offboard_lab.campaign.spec import Campaign, Run

Sink = Callable[[list[dict[str, Any]]], None]


class EngineError(Exception):
    """A worker died or a task failed outside a run (a run's own failure is its row)."""


# ------------------------------------------------------------------ results on disk
def cell(v: Any) -> str:
    """A CSV cell: empty for None, true/false, floats in full precision (repr)."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def parse_cell(text: str) -> Any:
    """The value of a CSV cell written by :func:`cell` (numbers, booleans, None, text)."""
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``results.csv`` (a line cut short by a kill is dropped)."""
    text = Path(path).read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return []
    header = rows[0]
    return [{k: parse_cell(v) for k, v in zip(header, r)} for r in rows[1:]
            if len(r) == len(header)]


class ResultsStore:
    """``DIR/results.csv`` and ``DIR/campaign.json`` of one campaign (see the module)."""

    def __init__(self, out: Path, c: Campaign, cols: list[str], mode: str) -> None:
        from offboard.cli import UsageError

        self.out, self.cols = out, cols
        self.csv = out / "results.csv"
        self.meta = out / "campaign.json"
        meta = {"campaign": c.file, "name": c.name, "hash": c.hash, "mode": mode,
                "runs": c.n_runs(), "columns": cols}
        self.done: set[str] = set()
        if self.csv.exists() or self.meta.exists():
            try:
                old = json.loads(self.meta.read_text())
            except (OSError, ValueError):
                raise UsageError("--out", str(out), "holds a results.csv without a readable "
                                 "campaign.json: not written by offboard campaign; use another "
                                 "directory") from None
            if old.get("hash") != c.hash:
                raise UsageError("--out", str(out), f"holds the results of another campaign "
                                 f"(hash {old.get('hash')}, this one {c.hash}: the campaign "
                                 f"file, its mission or its plant changed); use another --out "
                                 f"or remove {self.csv.name} and {self.meta.name}")
            if old.get("mode") != mode:
                raise UsageError("--out", str(out), f"holds {old.get('mode')} runs and this is "
                                 f"a {mode} campaign; use another --out")
            if old.get("columns") != cols:
                raise UsageError("--out", str(out), "holds results with other columns (written "
                                 "by another version of offboard); use another --out")
        self.meta.write_text(json.dumps(meta, indent=1) + "\n")
        if self.csv.exists():
            self._trim()
            self.done = {str(r["run_id"]) for r in read_results(self.csv)}
        else:
            self.csv.write_text(",".join(cols) + "\n")
        self._f: TextIO = open(self.csv, "a", newline="")  # noqa: SIM115 - kept open
        self._w = csv.writer(self._f, lineterminator="\n")

    def _trim(self) -> None:
        """Drop a last line cut short (a run killed while it was written)."""
        data = self.csv.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(self.csv, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Write rows and flush them to the file."""
        for r in rows:
            self._w.writerow([cell(r.get(k)) for k in self.cols])
            self.done.add(str(r["run_id"]))
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def rows(self) -> list[dict[str, Any]]:
        return read_results(self.csv)


# ------------------------------------------------------------------ progress
def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    """``[#####-----] 412/1000 41% 3.2 runs/s ETA 3m04s ok 400 other 12`` on stderr: redrawn
    in place on a terminal, a line every 10 s otherwise."""

    def __init__(self, total: int, done: int, stream: TextIO | None = None,
                 enabled: bool = True) -> None:
        self.total, self.done0, self.done = total, done, done
        self.ok = self.other = 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = self._last = time.monotonic()
        self._width = 0

    def update(self, rows: list[dict[str, Any]]) -> None:
        self.done += len(rows)
        for r in rows:
            if r.get("outcome") == "completed":
                self.ok += 1
            else:
                self.other += 1
        now = time.monotonic()
        if now - self._last >= (0.2 if self.tty else 10.0) or self.done >= self.total:
            self._last = now
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        n = self.done - self.done0
        rate = n / (now - self.t0) if now > self.t0 else 0.0
        left = self.total - self.done
        eta = _hms(left / rate) if rate > 0 else "?"
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        return (f"campaign [{bar}] {self.done}/{self.total} {100 * frac:3.0f}% "
                f"{rate:.2f} runs/s ETA {eta} ok {self.ok} other {self.other}")

    def _draw(self, now: float) -> None:
        if not self.enabled:
            return
        text = self.line(now)
        if self.tty:
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()


# ------------------------------------------------------------------ engines
def chunks(runs: Sequence[Run], size: int) -> Iterator[list[Run]]:
    for i in range(0, len(runs), size):
        yield list(runs[i:i + size])


def guided_chunks(runs: Sequence[Run], jobs: int, cap: int = 8) -> Iterator[list[Run]]:
    """Tasks of up to ``cap`` runs, shrinking to one run towards the end (a quarter of what
    is left per worker): rows arrive (and are saved) often, the per-task cost is spread,
    and no worker is left with a long last chunk while the others idle."""
    i = 0
    while i < len(runs):
        size = max(1, min(cap, (len(runs) - i) // (4 * jobs)))
        yield list(runs[i:i + size])
        i += size


_WORKER: dict[str, Any] = {}


def _init_worker(c: Campaign, link: bool) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    _WORKER["c"], _WORKER["link"] = c, link


def _run_chunk(runs: list[Run]) -> list[dict[str, Any]]:
    c, link = _WORKER["c"], _WORKER["link"]
    return [run_row(c, r, link) for r in runs]


def default_jobs(link: bool = False) -> int:
    """All cores (a link run is two busy processes: half of them)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return max(1, n // 2) if link else n


def run_local(c: Campaign, runs: Sequence[Run], sink: Sink, *, jobs: int, link: bool = False,
              chunk: int | None = None) -> None:
    """Fly ``runs`` on ``jobs`` local worker processes; ``sink`` gets each chunk's rows."""
    todo = chunks(runs, chunk) if chunk else guided_chunks(runs, jobs)
    ex = cf.ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker,
                                initargs=(c, link))
    pending: set[cf.Future[list[dict[str, Any]]]] = set()
    try:
        for part in todo:
            pending.add(ex.submit(_run_chunk, part))
            if len(pending) >= 3 * jobs:
                break
        while pending:
            done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for f in done:
                try:
                    rows = f.result()
                except BrokenProcessPool as exc:
                    raise EngineError(f"a worker process died ({exc})") from None
                sink(rows)
                more = next(todo, None)
                if more is not None:
                    pending.add(ex.submit(_run_chunk, more))
    except BaseException:
        for f in pending:
            f.cancel()
        _stop_workers(ex)
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _stop_workers(ex: cf.ProcessPoolExecutor) -> None:
    """Stop the pool's worker processes (ours) by their PIDs: terminate, then kill."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + 10.0
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(5.0)


def _reachable(address: str) -> None:
    """A UsageError unless something accepts TCP at the Ray address (HOST:PORT)."""
    from offboard.cli import UsageError

    hp = address.removeprefix("ray://")
    host, _, port = hp.rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5.0).close()
    except (OSError, ValueError) as exc:
        why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise UsageError("--address", address, f"no Ray cluster answers there ({why}): start "
                         f"one with `ray start --head` and give its address, or auto") from None


def _ray_batch(c: Campaign, runs: list[Run], link: bool) -> list[dict[str, Any]]:
    return [run_row(c, r, link) for r in runs]


def ray_module() -> Any:
    """``ray``, or a UsageError saying how to install it."""
    from offboard.cli import UsageError

    try:
        return importlib.import_module("ray")
    except ImportError:
        raise UsageError("--engine", "ray", "ray is not installed: pip install "
                                            "'offboard[ray]' (or pip install ray)") from None


def ray_batch_size(n: int, cpus: int) -> int:
    return max(1, math.ceil(n / (4 * max(1, cpus))))


def run_ray(c: Campaign, runs: Sequence[Run], sink: Sink, *, address: str | None,
            cpus: int | None, link: bool = False) -> None:
    """Fly ``runs`` on Ray: the cluster at ``address`` ("auto": the one ``ray start`` made
    on this machine), else a local instance of ``cpus`` CPUs; a Ray already initialised by
    the caller is used as it is."""
    from offboard.cli import UsageError

    ray = ray_module()
    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {"log_to_driver": False, "configure_logging": False}
        if address and address != "auto":
            _reachable(address)  # ray.init retries an address nobody answers for minutes
        try:
            if address:
                ray.init(address=address, **kw)
            else:
                ray.init(num_cpus=cpus, include_dashboard=False, **kw)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UsageError("--address", address or "(local)", f"Ray did not start or "
                             f"connect: {why}") from None
        started = True
    pending: list[Any] = []
    try:
        ncpu = int(ray.cluster_resources().get("CPU", 1))
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_batch)
        cref = ray.put(c)
        pending = [remote.remote(cref, part, link)
                   for part in chunks(runs, ray_batch_size(len(runs), ncpu))]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    rows = ray.get(ref)
                except Exception as exc:  # RayTaskError, WorkerCrashedError, ...
                    why = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                    raise EngineError(f"a Ray task failed: {type(exc).__name__}: "
                                      f"{why}") from None
                sink(rows)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
