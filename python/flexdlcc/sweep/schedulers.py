"""Where the points of a sweep run: a local process pool (restarted when a process dies) or
a Dask cluster; each finished point is handed to `on_row` as it comes."""
from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import signal
import uuid
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable

from .errors import INSTALL_HINT, SweepError
from .point import solve_point
from .storage import make_row

__all__ = ["POOL_RESTARTS", "run_local", "run_dask", "lost_row", "slots"]

_log = logging.getLogger("flexdlcc")


#: Restarts of a local process pool whose worker died (killed, out of memory) before the
#: points still unfinished are left as 'error' rows (not saved: a rerun solves them).
POOL_RESTARTS = 3


def _ignore_sigint() -> None:
    """Pool processes leave Ctrl-C to the parent, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(tasks: list, workers: int, on_row: Callable, mp_context: Any, started: Callable) -> None:
    """Run the tasks on a process pool; started() once its processes exist (with the fork
    start method they are forked at the first submit: before the progress display starts
    tqdm's monitor thread, so that no process forks with other threads running)."""
    ctx = multiprocessing.get_context(mp_context) if isinstance(mp_context, str) else mp_context
    pending = {key: args for key, args in tasks}
    restarts = 0
    while pending:
        ex = cf.ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx,
                                    initializer=_ignore_sigint)
        broken = False
        try:
            futs = {ex.submit(solve_point, *args): key for key, args in pending.items()}
            started()
            for f in cf.as_completed(futs):
                key = futs[f]
                try:
                    row = f.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. a disk error while saving: a row, not saved
                    row = lost_row(pending[key], exc)
                del pending[key]
                on_row(row)
        except BaseException:
            procs = list((getattr(ex, "_processes", None) or {}).values())  # shutdown() forgets them
            for p in procs:
                p.terminate()  # a point cut short leaves no trace (written into a temporary folder)
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.join(5)
            raise
        ex.shutdown(wait=True)
        if broken and pending:
            restarts += 1
            _log.warning("sweep: a pool process died (killed or out of memory); %s %d unfinished points",
                         "restarting the pool for" if restarts <= POOL_RESTARTS else "giving up on", len(pending))
            if restarts > POOL_RESTARTS:
                for key, args in list(pending.items()):
                    del pending[key]
                    on_row(lost_row(args, RuntimeError(f"the pool process died {restarts} times")))


def lost_row(args: tuple, exc: BaseException) -> dict:
    """The row of a point whose task did not return (not saved: a rerun solves it)."""
    _, point, key = args[:3]
    r = make_row(key, point, "error", f"{type(exc).__name__}: {exc} (not saved: a rerun solves this point)", 0.0)
    r["saved"] = False
    return r


def run_dask(client: Any, tasks: list, on_row: Callable, tag: str) -> None:
    """Run the tasks on the Dask cluster of `client` (task keys named by the sweep's `tag`);
    a task that raises (KilledWorker after repeated worker deaths, ...) is a row not saved."""
    try:
        from distributed import as_completed
    except ImportError:  # pragma: no cover - a client without distributed cannot exist
        raise SweepError(f"client=: dask.distributed is not installed ({INSTALL_HINT})") from None
    run = uuid.uuid4().hex[:8]
    futs = {}
    for key, args in tasks:
        f = client.submit(solve_point, *args, key=f"flexdlcc-sweep-{tag}-{run}-{key}", pure=False)
        futs[f] = (key, args)
    try:
        for f in as_completed(list(futs)):
            key, args = futs[f]
            try:
                row = f.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker after repeated worker deaths, ...
                row = lost_row(args, exc)
            on_row(row)
            f.release()
    except BaseException:
        client.cancel(list(futs))
        raise


def slots(client: Any, workers: int) -> int:
    """How many points run at once: the local pool's workers, or the cluster's threads."""
    if client is None:
        return workers
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - only for the progress display
        return 1
