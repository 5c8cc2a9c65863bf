"""Batches over a catalogue: ``meshmark batch embed|detect|trace`` (issue 10).

A batch is a list of tasks read from a directory (every mesh file in it) or a CSV manifest
(columns ``input`` and, as needed, ``output``, ``recipient``, ``payload``, ``asset``; relative
paths are relative to the manifest). Tasks run in this process (``workers=1``), in local worker
processes, or on a Dask cluster (``scheduler``: an address such as ``tcp://host:8786``, or a
``distributed`` Client / LocalCluster). Each task is independent and returns a plain record; one bad
file gives a record with its one-line error and never stops the batch.

Resumable: after every finished task the summary (``summary.json`` and ``summary.csv`` in the output
directory) is rewritten atomically; a re-run skips every task the summary records as done whose
output is still there with the recorded SHA-256. With a registry, a worker that finds its
recipient's copy already issued (and on disk) does not mark it again either, so a run interrupted
between the registry write and the summary write does no work twice. Registry writes are safe with
parallel workers (:mod:`meshmark.registry`; on a cluster the registry file must be on a filesystem
every worker sees, with working file locks).
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from meshmark.errors import MeshmarkError

ACTIONS = ("embed", "detect", "trace")
SUFFIXES = (".ply", ".obj", ".off", ".stl", ".glb", ".gltf")


@dataclass(frozen=True)
class Task:
    index: int
    action: str
    input: str
    output: str | None = None
    recipient: str | None = None
    payload: str | None = None
    asset: str | None = None

    @property
    def ident(self) -> str:
        """What makes two tasks the same work (for resuming)."""
        return json.dumps([self.action, self.input, self.output, self.recipient, self.payload,
                           self.asset])


@dataclass(frozen=True)
class Options:
    """What every task of a batch shares."""

    key: str | None = None
    payload: str | None = None          # default payload (detect; embed without a registry)
    recipient: str | None = None        # default recipient (embed with a registry)
    registry: str | None = None
    params: dict = field(default_factory=dict)   # Params fields set on the command line
    min_distance: int | None = None
    threads: int | None = None          # BLAS / OpenMP / numba threads per task (None: as they are)


def read_tasks(source, action: str, out_dir) -> list[Task]:
    """The tasks of a batch from a directory of meshes or a CSV manifest."""

    if action not in ACTIONS:
        raise MeshmarkError(f"batch action must be one of {', '.join(ACTIONS)}, not {action!r}")
    source, out_dir = Path(source), Path(out_dir)
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in SUFFIXES and p.is_file())
        if not files:
            raise MeshmarkError(f"{source}: no mesh files ({', '.join(SUFFIXES)})")
        rows = [{"input": str(p)} for p in files]
        base = source
    elif source.is_file():
        try:
            rows = list(csv.DictReader(io.StringIO(source.read_text(encoding="utf-8-sig"))))
        except (UnicodeDecodeError, csv.Error) as exc:
            raise MeshmarkError(f"{source}: not a CSV manifest ({exc})") from None
        if not rows or "input" not in rows[0]:
            raise MeshmarkError(f"{source}: a manifest needs an 'input' column and at least one row")
        base = source.parent
    else:
        raise MeshmarkError(f"{source}: no such file or directory")
    tasks = []
    for i, row in enumerate(rows):
        inp = Path(row["input"] or "")
        inp = inp if inp.is_absolute() else base / inp
        out = None
        if action == "embed":
            out = row.get("output") or ""
            if out:
                out = str(Path(out) if Path(out).is_absolute() else out_dir / out)
            else:
                stem = inp.stem + (f"-{row['recipient']}" if row.get("recipient") else "")
                out = str(out_dir / f"{stem}{inp.suffix}")
        tasks.append(Task(i, action, str(inp), out, row.get("recipient") or None,
                          row.get("payload") or None, row.get("asset") or None))
    return tasks


def _sha256(path) -> str:
    from meshmark.mesh import file_sha256

    return file_sha256(path)


def run_task(task: Task, options: Options) -> dict:
    """Run one task; never raises (an error becomes the record's one-line ``error``)."""
    t0 = time.perf_counter()
    record = {**asdict(task), "status": "ok", "error": None}
    try:
        with _thread_limit(options.threads):
            result = _run(task, options)
        assert not set(result) & set(asdict(task)), "results must not overwrite the task's fields"
        record.update(result)
    except BaseException as exc:  # noqa: BLE001 - one bad file must not stop the batch
        if isinstance(exc, KeyboardInterrupt | SystemExit):
            raise
        from meshmark.errors import MeshmarkError

        record["status"] = "error"
        if isinstance(exc, MeshmarkError):
            record["error"] = str(exc)
        elif isinstance(exc, OSError):
            record["error"] = f"{exc.strerror or exc}: {exc.filename or ''}".rstrip(": ")
        else:
            record["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
    record["seconds"] = round(time.perf_counter() - t0, 3)
    return record


class _thread_limit:
    """Limit BLAS/OpenMP (threadpoolctl) and numba threads inside a task: several workers on a few
    cores, each free to use every core, oversubscribe them (``benchmarks/bench_batch.py
    --no-thread-limit`` shows it)."""

    def __init__(self, n: int | None):
        self.n, self._ctl, self._numba = n, None, None

    def __enter__(self):
        if self.n:
            import numba
            from threadpoolctl import threadpool_limits

            self._ctl = threadpool_limits(limits=self.n)
            self._numba = numba.get_num_threads()
            numba.set_num_threads(min(self.n, numba.config.NUMBA_NUM_THREADS))
        return self

    def __exit__(self, *exc):
        if self._ctl is not None:
            import numba

            self._ctl.restore_original_limits()
            numba.set_num_threads(self._numba)


def _run(task: Task, options: Options) -> dict:
    from meshmark.errors import MeshmarkError
    from meshmark.mesh import load_mesh, save_mesh
    from meshmark.params import Params
    from meshmark.payload import parse_hex
    from meshmark.watermark import detect, embed

    params = Params(**options.params)
    if task.action == "trace":
        from meshmark.registry import Registry
        from meshmark.trace import trace_suspect

        if not options.registry:
            raise MeshmarkError("batch trace needs --registry")
        with Registry(options.registry, create=False) as reg:
            rows = reg.issued(key=options.key, asset=task.asset)
        if not rows:
            raise MeshmarkError("no marks issued under this key")
        mesh = load_mesh(task.input)
        result, _ = trace_suspect(mesh.vertices, mesh.faces, rows, key=options.key)
        b = result.best
        return {"identified": result.identified,
                "recipient_found": b.issued.recipient if result.identified else None,
                "correlation": b.correlation, "false_positive_probability":
                    b.false_positive_probability, "input_sha256": _sha256(task.input)}
    payload = task.payload or options.payload
    if task.action == "detect":
        if not payload:
            raise MeshmarkError("batch detect needs --payload or a 'payload' column")
        det = detect(load_mesh(task.input), parse_hex(payload, params.n_bits), key=options.key,
                     params=params)
        return {"detected": det.detected, "correlation": det.max_correlation,
                "false_positive_probability": det.false_positive_probability,
                "input_sha256": _sha256(task.input)}
    # embed
    out = Path(task.output)
    if not out.parent.is_dir():
        raise MeshmarkError(f"output directory {out.parent} does not exist")
    if out.exists() and Path(task.input).exists() and out.samefile(task.input):
        raise MeshmarkError(f"output {out} is the input file: refusing to overwrite it")
    recipient = task.recipient or options.recipient
    mesh = load_mesh(task.input)
    if options.registry is None:
        if recipient:
            raise MeshmarkError("a recipient needs --registry (it records who got which payload)")
        if not payload:
            raise MeshmarkError("batch embed needs --payload, a 'payload' column, or --registry "
                                "with recipients")
        marked, report = embed(mesh, parse_hex(payload, params.n_bits), key=options.key,
                               params=params, target=out)
        save_mesh(marked, out)
        return {"marked_payload": payload, "carriers": report.n_marked_regions,
                "output_sha256": _sha256(out)}
    from meshmark.registry import Registry

    if not recipient:
        raise MeshmarkError("batch embed with --registry needs --recipient or a 'recipient' column")
    asset = task.asset or Path(task.input).name
    with Registry(options.registry) as reg:
        for r in reg.issued(key=options.key, asset=asset):
            if r.recipient == recipient and out.is_file() and r.output_sha256 == _sha256(out):
                return {"marked_payload": r.payload, "mark_id": r.id, "output_sha256": r.output_sha256,
                        "resumed": True}
        issued = reg.reserve(asset=asset, recipient=recipient, key=options.key, params=params,
                             input_sha256=_sha256(task.input), min_distance=options.min_distance)
        try:
            marked, report = embed(mesh, parse_hex(issued.payload, params.n_bits),
                                   key=options.key, params=params, target=out)
            save_mesh(marked, out)
            digest = _sha256(out)
            reg.confirm(issued.id, output_name=out.name, output_sha256=digest)
        except BaseException:
            reg.cancel(issued.id)
            raise
    return {"marked_payload": issued.payload, "mark_id": issued.id, "carriers": report.n_marked_regions,
            "output_sha256": digest}


@dataclass(frozen=True)
class Summary:
    records: tuple[dict, ...]       # one per task, in task order
    ran: int                        # tasks run by this call (the rest were done before)

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.records if r["status"] == "error"]

    @property
    def done(self) -> list[dict]:
        return [r for r in self.records if r["status"] == "ok"]


def _previous(out_dir: Path) -> dict[str, dict]:
    path = out_dir / "summary.json"
    if not path.is_file():
        return {}
    try:
        records = json.loads(path.read_text(encoding="utf-8"))["records"]
    except (ValueError, KeyError, TypeError):
        return {}   # an unreadable summary: redo everything rather than trust it
    done = {}
    for r in records:
        if r.get("status") != "ok":
            continue
        if r.get("action") == "embed" and not (
                r.get("output") and Path(r["output"]).is_file()
                and r.get("output_sha256") == _sha256(r["output"])):
            continue
        task = Task(**{k: r.get(k) for k in Task.__dataclass_fields__})
        done[task.ident] = r
    return done


def _write_summary(out_dir: Path, records: list[dict]) -> None:
    from meshmark.mesh import atomic_write

    atomic_write(out_dir / "summary.json", json.dumps({"records": records}, indent=1,
                                                      default=str) + "\n")
    first = ("index", "action", "input", "output", "recipient", "status", "error")
    fields = [*first, *sorted({k for r in records for k in r} - set(first))]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in records:
        w.writerow(r)
    atomic_write(out_dir / "summary.csv", buf.getvalue())


def run_batch(tasks: list[Task], options: Options, out_dir, *, workers: int = 1,
              scheduler=None, progress: Callable[[int, int, dict], None] | None = None) -> Summary:
    """Run ``tasks``, skipping those a previous run in ``out_dir`` finished; see the module notes.

    ``progress(done, total, record)`` is called after each task.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    before = _previous(out_dir)
    records: dict[int, dict] = {}
    todo = []
    for t in tasks:
        if t.ident in before:
            records[t.index] = {**before[t.ident], "index": t.index}
        else:
            todo.append(t)
    total = len(tasks)

    def finished(record: dict) -> None:
        records[record["index"]] = record
        _write_summary(out_dir, [records[i] for i in sorted(records)])
        if progress:
            progress(len(records), total, record)

    if todo:
        for record in _execute(todo, options, workers, scheduler):
            finished(record)
    else:
        _write_summary(out_dir, [records[i] for i in sorted(records)])
    return Summary(tuple(records[i] for i in sorted(records)), ran=len(todo))


def _execute(todo: list[Task], options: Options, workers: int, scheduler):
    if scheduler is not None:
        from distributed import Client, as_completed

        own = isinstance(scheduler, str)
        if own:
            try:
                client = Client(scheduler, timeout="10s")
            except Exception as exc:  # whatever distributed raises: one line
                # not only ValueError / OSError / TimeoutError: on a loaded machine distributed's
                # own IO loop can fail to start within its 10 s and raise a bare AssertionError
                # (seen in a test run sharing the 2 cores with three benchmarks)
                why = str(exc) or type(exc).__name__
                raise MeshmarkError(f"scheduler {scheduler!r}: cannot connect ({why})") from None
        else:
            client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        try:
            futures = client.map(run_task, todo, options=options, pure=False)
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            if own or not isinstance(scheduler, Client):
                client.close()
    elif workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            for fut in as_completed([pool.submit(run_task, t, options) for t in todo]):
                yield fut.result()
    else:
        for t in todo:
            yield run_task(t, options)
