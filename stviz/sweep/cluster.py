"""Dask: chunks of a sweep on a dask.distributed cluster (``--dask ADDRESS``)."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stviz.errors import MissingDependency, UserError
from stviz.sweep.common import SweepError
from stviz.sweep.plan import _Plan, fly_chunk

#: seconds to wait for a dask scheduler
DASK_CONNECT_TIMEOUT = 10.0


def _fly_on_dask(
    client: Any,
    plan: _Plan,
    bounds: list[tuple[int, int]],
    metrics_from: float,
    metric_index: int,
    n_workers: int,
) -> Iterator[tuple[tuple[int, int], tuple[NDArray[np.float64], NDArray[np.int64]]]]:
    """Submit the chunks (a few in flight per worker) and yield their results as they come."""
    try:
        from distributed import as_completed
    except ImportError:
        raise MissingDependency("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    token = uuid.uuid4().hex[:12]
    pending = iter(enumerate(bounds))
    where: dict[str, tuple[int, int]] = {}

    def submit() -> Any:
        nxt = next(pending, None)
        if nxt is None:
            return None
        i, (lo, hi) = nxt
        fut = client.submit(
            fly_chunk,
            plan.chunk(lo, hi),
            metrics_from,
            metric_index,
            key=f"stviz-sweep-{token}-{i}",
            pure=False,
        )
        where[fut.key] = (lo, hi)
        return fut

    first = [f for f in (submit() for _ in range(2 * n_workers + 1)) if f is not None]
    live = list(first)
    ac = as_completed(first, loop=client.loop, with_results=True)
    try:
        for fut, result in ac:
            nxt = submit()
            if nxt is not None:
                live.append(nxt)
                ac.add(nxt)
            yield where[fut.key], result
    except UserError:
        raise
    except Exception as err:
        client.cancel(live)
        text = " ".join(str(err).split()) or type(err).__name__
        raise SweepError(f"--dask: a chunk failed on the cluster: {type(err).__name__}: {text}") from None


def connect(address: str, timeout: float | None = None) -> Any:
    """A ``dask.distributed.Client`` on the scheduler at ``address``; one-line errors naming --dask."""
    try:
        from distributed import Client
    except ImportError:
        raise MissingDependency("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        return Client(address, timeout=timeout or DASK_CONNECT_TIMEOUT, set_as_default=False)
    except Exception as err:  # OSError, TimeoutError, ValueError for a malformed address
        text = " ".join(str(err).split()) or type(err).__name__
        raise SweepError(f"--dask: cannot reach a dask scheduler at {address!r}: {text}") from None
