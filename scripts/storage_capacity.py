"""How many finished trials per second the study storages absorb from many worker processes.

A standalone measurement (not a test, not run by ``make``). For every storage in

* ``sqlite``: a SQLite file, opened as halfcar-tune opens it (WAL, 60 s busy timeout);
* ``journal``: an Optuna journal file (halfcar-tune's checked journal backend);
* ``postgresql``: PostgreSQL, one direct connection per process;
* ``redis``: Optuna's journal on Redis (``optuna.storages.journal.JournalRedisBackend``);
* ``grpc-sqlite`` / ``grpc-postgresql``: Optuna's gRPC storage proxy
  (``optuna.storages.run_grpc_proxy_server`` in its own process, in front of the SQLite file or
  of PostgreSQL; the workers use ``optuna.storages.GrpcStorageProxy``)

and for every number k of worker processes (``multiprocessing``, spawn), each process loops
for ``--seconds``: (a) builds a batch of finished trials in memory (ten log-uniform weights
``w_x`` ... ``w_f2``, three objective values, ten constraints stored as Optuna's
``set_constraint`` stores them, in system attributes ``constraints:NAME``, and four user
attributes, one of them a dict of 16 floats), (b) writes the batch with
:func:`halfcar_tune.study.store.optuna_adapter.write_finished_trials` (one transaction or journal
append per batch on RDB and journal storages; one ``create_new_trial(template_trial=...)``
per trial through the gRPC proxy), and (c) reads the other workers' new trials with its
:class:`~halfcar_tune.study.store.optuna_adapter.TrialCursor`. Batches of 20 trials and of 1 trial
(Optuna's usual one write per trial) are measured.

Reported per measurement: the stored trials per second summed over all processes (the stored
trials divided by the wall time from the common start to the last process's end), the CPU
share of the worker processes (CPU time over wall time; mean, min, max), the CPU used by the
server processes (PostgreSQL backends, ``redis-server``, the gRPC proxy), the machine's busy
share from ``/proc/stat`` (other users' load included), where the worker's wall time went
(build / write / read), and a check that the storage holds exactly the trials the workers
wrote, each under the id that ``write_finished_trials`` returned. Every measurement uses a
fresh study (a fresh file for SQLite and journal, a fresh key prefix on Redis); PostgreSQL and
Redis studies are deleted afterwards. A storage that cannot be reached (no server, a client
package missing) is reported as skipped, with the reason.

Run, with the Redis and gRPC client packages outside the project's environment::

    python -m pip install --target /tmp/extra redis grpcio protobuf
    PYTHONPATH=.:/tmp/extra python scripts/storage_capacity.py [--seconds 8] [--json out.json]

It is a benchmark: run it on an otherwise idle machine, and compare ``uptime`` before and after.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import random
import shutil
import socket
import statistics
import sys
import tempfile
import time
import traceback
import uuid
from dataclasses import asdict, dataclass, field
from typing import Any

STORAGES = ("sqlite", "journal", "postgresql", "redis", "grpc-sqlite", "grpc-postgresql")
NAMES = ("x", "theta", "xp1", "xp2", "xt1", "xt2", "xp1_acc", "xp2_acc", "f1", "f2")
"""halfcar-tune's Table 3 variables: one weight ``w_NAME`` and one constraint each."""
BARRIER_TIMEOUT = 180.0
"""Seconds the processes may take to start, open the storage and load the study."""


@dataclass(frozen=True)
class Spec:
    """How a worker process opens one storage (picklable)."""

    kind: str
    url: str = ""
    """halfcar-tune storage URL (``sqlite``, ``journal``, ``postgresql``), the Redis URL, or
    the URL of the storage behind the gRPC proxy."""
    prefix: str = ""
    """Redis key prefix."""
    port: int = 0
    """gRPC proxy port (on 127.0.0.1)."""


def open_storage(spec: Spec, *, direct: bool = False) -> Any:
    """The Optuna storage of ``spec``; with ``direct``, the storage behind a gRPC proxy."""
    if spec.kind in ("sqlite", "journal", "postgresql") or (direct and spec.kind != "redis"):
        from halfcar_tune.study.store.storage import parse_storage

        return parse_storage(spec.url).open()
    if spec.kind == "redis":
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalRedisBackend

        return JournalStorage(JournalRedisBackend(spec.url, prefix=spec.prefix))
    from optuna.storages import GrpcStorageProxy

    proxy = GrpcStorageProxy(host="127.0.0.1", port=spec.port)
    proxy.wait_server_ready(timeout=60)
    return proxy


def serve_grpc(url: str, port: int) -> None:
    """The gRPC proxy server's process: Optuna's proxy in front of ``url`` (wrapped in
    Optuna's cache, as ``run_grpc_proxy_server``'s documentation asks)."""
    from optuna.storages import get_storage, run_grpc_proxy_server

    from halfcar_tune.study.store.storage import parse_storage

    quiet()
    run_grpc_proxy_server(get_storage(parse_storage(url).open()), host="127.0.0.1", port=port)


def quiet() -> None:
    """No Optuna log lines and no experimental-feature warnings (the gRPC proxy is one)."""
    import warnings

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def make_trial(rng: random.Random, worker: str, origin: str) -> Any:
    """One finished trial as a halfcar-tune search worker hands it to the storage."""
    from optuna.distributions import FloatDistribution
    from optuna.trial import create_trial

    dists = {f"w_{n}": FloatDistribution(1e-3, 1e3, log=True) for n in NAMES}
    params = {k: math.exp(rng.uniform(math.log(1e-3), math.log(1e3))) for k in dists}
    return create_trial(
        values=[rng.uniform(0.1, 10.0) for _ in range(3)],
        params=params, distributions=dists,
        constraints={n: rng.uniform(-1.0, 0.2) for n in NAMES},
        user_attrs={"worker": worker, "origin": origin,
                    "x90": {f"c{i}:{n}": rng.uniform(0.0, 0.1)
                            for i in range(2) for n in NAMES[:8]},
                    "spectral_abscissa": -rng.uniform(0.1, 5.0)})


def worker(spec: Spec, study_name: str, batch: int, seconds: float, index: int,
           start: Any, end: Any, done: Any, results: Any) -> None:
    """One worker process: build, write, read, until ``seconds`` have passed."""
    out: dict[str, Any] = {"index": index}
    try:
        import optuna

        from halfcar_tune.study.store.optuna_adapter import TrialCursor, write_finished_trials

        quiet()
        storage = open_storage(spec)
        study = optuna.load_study(study_name=study_name, storage=storage)
        cursor = TrialCursor(study)
        seen = {t.user_attrs["origin"] for t in cursor.new_finished()}
        rng = random.Random(index)
        name = f"{socket.gethostname()}:{os.getpid()}"
        # warm up the code paths with one trial (written before the start, it is not counted
        # in the rate, but it is part of the study the check reads)
        warm = [make_trial(rng, name, f"{index}:warm")]
        wrote: list[tuple[int, str]] = list(zip(write_finished_trials(study, warm, cursor),
                                                [f"{index}:warm"], strict=True))
        seen.update(t.user_attrs["origin"] for t in cursor.new_finished())
        start.wait(BARRIER_TIMEOUT)
        t0, c0 = time.monotonic(), time.process_time()
        deadline = t0 + seconds
        build_s = write_s = read_s = 0.0
        written = batches = read = read_own = 0
        own: set[int] = set()
        seq = 0
        while time.monotonic() < deadline:
            ta = time.monotonic()
            origins = [f"{index}:{seq + i}" for i in range(batch)]
            frozens = [make_trial(rng, name, o) for o in origins]
            seq += batch
            tb = time.monotonic()
            ids = write_finished_trials(study, frozens, cursor)
            tc = time.monotonic()
            fresh = cursor.new_finished()
            td = time.monotonic()
            build_s += tb - ta
            write_s += tc - tb
            read_s += td - tc
            written += len(ids)
            batches += 1
            wrote += zip(ids, origins, strict=True)
            own.update(ids)
            read += len(fresh)
            read_own += sum(t._trial_id in own for t in fresh)
            seen.update(t.user_attrs["origin"] for t in fresh)
        t1, c1 = time.monotonic(), time.process_time()
        # once every worker has written its last batch, the cursor should have returned
        # every trial of the study that its owner did not write
        end.wait(BARRIER_TIMEOUT)
        seen.update(t.user_attrs["origin"] for t in cursor.new_finished())
        seen.update(o for _, o in wrote)
        out.update(t0=t0, t1=t1, cpu=c1 - c0, written=written, batches=batches, read=read,
                   read_own=read_own, build_s=build_s, write_s=write_s, read_s=read_s,
                   wrote=wrote, seen=seen)
    except BaseException:
        out["error"] = traceback.format_exc()
        for barrier in (start, end):
            if not barrier.broken:
                barrier.abort()  # let the parent and the other workers go on
    results.put(out)
    try:
        done.wait(BARRIER_TIMEOUT)  # stay alive (connections open) while CPU is sampled
    except Exception:
        pass


# ---------------------------------------------------------------------- CPU accounting
def machine_ticks() -> tuple[int, int]:
    """``(busy, total)`` clock ticks of all CPUs so far (``/proc/stat``)."""
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    total = sum(fields[:8])
    return total - idle, total


def process_ticks(names: tuple[str, ...], pids: tuple[int, ...] = ()) -> dict[int, int]:
    """CPU ticks (user + system) of the processes named ``names`` and of ``pids``."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        rest = stat[stat.rindex(")") + 2:].split()
        if comm in names or int(entry) in pids:
            out[int(entry)] = int(rest[11]) + int(rest[12])  # utime, stime
    return out


def server_names(kind: str) -> tuple[str, ...]:
    if kind.endswith("postgresql"):
        return ("postgres",)
    if kind == "redis":
        return ("redis-server",)
    return ()


# ---------------------------------------------------------------------- one measurement
@dataclass
class Result:
    storage: str
    k: int
    batch: int
    status: str = "ok"
    reason: str = ""
    trials_per_s: float = 0.0
    stored: int = 0
    wall_s: float = 0.0
    cpu_share_mean: float = 0.0
    cpu_share_min: float = 0.0
    cpu_share_max: float = 0.0
    server_cpu_share: float = 0.0
    """CPU seconds of the server processes per wall second (1.0 = one core)."""
    machine_busy: float = 0.0
    """Busy share of all the machine's CPUs during the run."""
    build_frac: float = 0.0
    write_frac: float = 0.0
    read_frac: float = 0.0
    write_ms_per_batch: float = 0.0
    read_per_s: float = 0.0
    read_own: int = 0
    check: str = ""
    errors: list[str] = field(default_factory=list)


def _cleanup(spec: Spec, study_name: str) -> None:
    """Delete a PostgreSQL study or a Redis prefix (files go with their folder)."""
    if spec.kind.endswith("postgresql"):
        import optuna

        try:
            optuna.delete_study(study_name=study_name, storage=open_storage(spec, direct=True))
        except KeyError:
            pass
    elif spec.kind == "redis":
        import redis

        client = redis.Redis.from_url(spec.url)
        keys = list(client.scan_iter(f"{spec.prefix}:*", count=1000))
        for i in range(0, len(keys), 1000):
            client.delete(*keys[i:i + 1000])
        client.close()


def _check(spec: Spec, study_name: str, wrote: list[tuple[int, str]]) -> str:
    """Whether the storage holds exactly the workers' trials, under the ids returned."""
    import optuna

    storage = open_storage(spec, direct=True)
    study = optuna.load_study(study_name=study_name, storage=storage)
    trials = study._storage.get_all_trials(study._study_id, deepcopy=False)
    by_id = {t._trial_id: t.user_attrs.get("origin") for t in trials}
    origins = [o for o in by_id.values()]
    wrong = sum(by_id.get(tid) != origin for tid, origin in wrote)
    problems = []
    if len(trials) != len(wrote):
        problems.append(f"{len(trials)} stored, {len(wrote)} written")
    if len(set(origins)) != len(origins):
        problems.append(f"{len(origins) - len(set(origins))} duplicated")
    if sorted(t.number for t in trials) != list(range(len(trials))):
        problems.append("numbers not 0..n-1")
    if wrong:
        problems.append(f"{wrong} of {len(wrote)} returned ids name another trial")
    return "; ".join(problems) or f"ok ({len(trials)} trials)"


def measure(spec: Spec, k: int, batch: int, seconds: float) -> Result:
    """Run k workers on a fresh study of ``spec``."""
    import optuna

    res = Result(spec.kind, k, batch)
    ctx = mp.get_context("spawn")
    study_name = f"storage-capacity-{uuid.uuid4().hex[:12]}"
    server = None
    procs: list[Any] = []
    try:
        if spec.kind.startswith("grpc"):
            server = ctx.Process(target=serve_grpc, args=(spec.url, spec.port), daemon=True)
            server.start()
        optuna.create_study(study_name=study_name, storage=open_storage(spec),
                            directions=["minimize"] * 3)
        start, end, done = ctx.Barrier(k + 1), ctx.Barrier(k), ctx.Barrier(k + 1)
        results = ctx.Queue()
        procs = [ctx.Process(target=worker, args=(spec, study_name, batch, seconds, i, start,
                                                  end, done, results), daemon=True)
                 for i in range(k)]
        for p in procs:
            p.start()
        names = server_names(spec.kind)
        pids = (server.pid,) if server is not None else ()
        try:
            start.wait(BARRIER_TIMEOUT)
        except Exception:
            pass
        m0, s0 = machine_ticks(), process_ticks(names, pids)
        t_start = time.monotonic()
        outs = [results.get(timeout=seconds + BARRIER_TIMEOUT) for _ in procs]
        t_end = time.monotonic()
        m1, s1 = machine_ticks(), process_ticks(names, pids)
        try:
            done.wait(BARRIER_TIMEOUT)
        except Exception:
            pass
        for p in procs:
            p.join(30)
            if p.is_alive():
                p.terminate()
                p.join()
        res.errors = [o["error"].strip().splitlines()[-1] for o in outs if "error" in o]
        good = [o for o in outs if "error" not in o]
        if res.errors:
            res.status = "failed"
            res.reason = res.errors[0]
        if good:
            t0 = min(o["t0"] for o in good)
            t1 = max(o["t1"] for o in good)
            res.wall_s = t1 - t0
            res.stored = sum(o["written"] for o in good)
            res.trials_per_s = res.stored / res.wall_s
            shares = [o["cpu"] / (o["t1"] - o["t0"]) for o in good]
            res.cpu_share_mean = statistics.fmean(shares)
            res.cpu_share_min, res.cpu_share_max = min(shares), max(shares)
            busy = sum(o["t1"] - o["t0"] for o in good)
            res.build_frac = sum(o["build_s"] for o in good) / busy
            res.write_frac = sum(o["write_s"] for o in good) / busy
            res.read_frac = sum(o["read_s"] for o in good) / busy
            res.write_ms_per_batch = 1e3 * sum(o["write_s"] for o in good) / max(
                1, sum(o["batches"] for o in good))
            res.read_per_s = sum(o["read"] for o in good) / res.wall_s
            res.read_own = sum(o["read_own"] for o in good)
            hz = os.sysconf("SC_CLK_TCK")
            server_ticks = sum(v - s0.get(pid, 0) for pid, v in s1.items())
            res.server_cpu_share = server_ticks / hz / (t_end - t_start)
            res.machine_busy = (m1[0] - m0[0]) / max(1, m1[1] - m0[1])
            wrote = [tuple(w) for o in good for w in o["wrote"]]
            if not res.errors:
                res.check = _check(spec, study_name, wrote)  # type: ignore[arg-type]
                every = {origin for _, origin in wrote}
                missed = max(good, key=lambda o: len(every - o["seen"]))
                if every - missed["seen"]:
                    res.check += (f"; a cursor missed {len(every - missed['seen'])} trials "
                                  f"(e.g. {sorted(every - missed['seen'])[:3]})")
    except Exception as exc:
        text = str(exc).strip().splitlines()
        res.status = "failed"
        res.reason = f"{type(exc).__name__}: {text[0] if text else ''}"
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
                p.join()
        try:
            _cleanup(spec, study_name)
        except Exception as exc:
            res.errors.append(f"cleanup: {type(exc).__name__}: {exc}")
        if server is not None:
            server.terminate()
            server.join(10)
    return res


# ---------------------------------------------------------------------- storages
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def reachable(kind: str, args: argparse.Namespace) -> str | None:
    """Why ``kind`` cannot be measured, or None."""
    try:
        if kind.endswith("postgresql"):
            import sqlalchemy

            engine = sqlalchemy.create_engine(args.pg_url, connect_args={"connect_timeout": 5})
            with engine.connect() as conn:
                conn.execute(sqlalchemy.text("SELECT 1"))
            engine.dispose()
        if kind == "redis":
            import redis

            redis.Redis.from_url(args.redis_url, socket_connect_timeout=5).ping()
        if kind.startswith("grpc"):
            import grpc  # noqa: F401
            from optuna.storages import GrpcStorageProxy  # noqa: F401
    except Exception as exc:
        text = str(exc).strip().splitlines()
        return f"{type(exc).__name__}: {text[0] if text else ''}"
    return None


def spec_for(kind: str, args: argparse.Namespace, folder: str, n: int) -> Spec:
    """A fresh storage of ``kind`` (a new file, a new Redis prefix, a new proxy port)."""
    if kind in ("sqlite", "grpc-sqlite"):
        url = f"sqlite:///{folder}/m{n}.db"
    elif kind == "journal":
        url = f"journal:{folder}/m{n}.journal"
    else:
        url = args.pg_url
    if kind == "redis":
        return Spec(kind, args.redis_url, prefix=f"storage-capacity-{uuid.uuid4().hex[:12]}")
    if kind.startswith("grpc"):
        return Spec(kind, url, port=_free_port())
    return Spec(kind, url)


# ---------------------------------------------------------------------- report
def table(results: list[Result], ks: list[int], batches: list[int]) -> str:
    """Markdown table: storage x k, trials/s (worker CPU share) per batch size."""
    head = "| storage | " + " | ".join(f"k={k}, batch {b}" for b in batches for k in ks) + " |"
    lines = [head, "|" + "---|" * (1 + len(ks) * len(batches))]
    kinds = list(dict.fromkeys(r.storage for r in results))
    for kind in kinds:
        cells = []
        for b in batches:
            for k in ks:
                r = next((r for r in results if (r.storage, r.k, r.batch) == (kind, k, b)),
                         None)
                if r is None or r.status == "skipped":
                    cells.append("skipped")
                elif r.status != "ok":
                    cells.append(f"failed ({r.trials_per_s:.0f})")
                else:
                    cells.append(f"{r.trials_per_s:.0f} ({100 * r.cpu_share_mean:.0f} %)")
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--storages", default=",".join(STORAGES))
    parser.add_argument("--ks", default="1,2,4,8")
    parser.add_argument("--batches", default="20,1")
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--pg-url", default="postgresql://postgres@127.0.0.1:5432/test")
    parser.add_argument("--redis-url", default="redis://127.0.0.1:6379/0")
    parser.add_argument("--json", help="also write every result to this file")
    args = parser.parse_args(argv)
    kinds = [s for s in args.storages.split(",") if s]
    unknown = set(kinds) - set(STORAGES)
    if unknown:
        parser.error(f"unknown storages {sorted(unknown)}; choose from {STORAGES}")
    ks = [int(v) for v in args.ks.split(",")]
    batches = [int(v) for v in args.batches.split(",")]

    import optuna

    quiet()
    print(f"optuna {optuna.__version__}, python {sys.version.split()[0]}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()}", flush=True)
    folder = tempfile.mkdtemp(prefix="storage-capacity-")
    results: list[Result] = []
    n = 0
    try:
        for kind in kinds:
            why = reachable(kind, args)
            for batch in batches:
                for k in ks:
                    if why is not None:
                        results.append(Result(kind, k, batch, "skipped", why))
                        continue
                    n += 1
                    r = measure(spec_for(kind, args, folder, n), k, batch, args.seconds)
                    results.append(r)
                    print(f"{kind:16s} k={k} batch={batch:2d}: {r.status:6s} "
                          f"{r.trials_per_s:7.0f} trials/s, worker CPU "
                          f"{100 * r.cpu_share_mean:3.0f} % ({100 * r.cpu_share_min:.0f}-"
                          f"{100 * r.cpu_share_max:.0f}), server CPU "
                          f"{100 * r.server_cpu_share:3.0f} %, machine "
                          f"{100 * r.machine_busy:3.0f} %, build/write/read "
                          f"{100 * r.build_frac:.0f}/{100 * r.write_frac:.0f}/"
                          f"{100 * r.read_frac:.0f} %, {r.write_ms_per_batch:.1f} ms/write, "
                          f"check: {r.check or r.reason}  load {os.getloadavg()[0]:.2f}",
                          flush=True)
            if why is not None:
                print(f"{kind:16s} skipped: {why}", flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print()
    print("trials/s stored, all processes together (mean CPU share of a worker process)")
    print(table(results, ks, batches))
    if args.json:
        with open(args.json, "w") as f:
            json.dump([asdict(r) for r in results], f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
