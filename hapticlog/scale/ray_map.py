"""Ray glue: `ordered_map` runs a pure function over items as Ray tasks and yields the results in
input order, so a driver can commit them one by one exactly as a local loop would.

Ray does the work that matters: scheduling on the cluster's CPUs, shipping arguments and results
through its object store, and re-running a task whose worker process or node died
(`max_retries`, Ray's own retry of system failures; an exception raised by `fn` itself is not
retried, it is deterministic). What is here is only: items grouped into blocks (one task per
block, so Ray's per-task cost is paid once per `block` items), a bounded window of blocks in
flight (so results wait in the object store for at most `window` blocks, not for the whole run),
and in-order collection. Ray is imported only when one of these functions is called.

`fn` must be a module-level function (Ray pickles it by reference; every node needs the same
hapticlog installed) and a pure function of its item: a retried block then returns exactly what
the first attempt would have, so the result is identical to `map(fn, items)`. docs/scale.md.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import socket
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from hapticlog.errors import HapticlogError

ENV_VAR = "HAPTICLOG_RAY"  # the address, when --ray is not given
DEFAULT_BLOCK = 8  # items per Ray task; why 8: docs/scale.md, "Block size"
DEFAULT_RETRIES = 3  # re-runs of a block whose worker or node died, before the run stops
CONNECT_TIMEOUT_S = 5.0


def _ray_settings() -> None:
    """Environment Ray reads when it is imported: call before `import ray`.

    A driver started by `uv run` (as `./hl test` starts pytest) would otherwise make Ray start every
    worker with `uv run` in a copy of the working directory, which lacks the project's `.tools/uv`:
    the workers die at start and the run hangs. Every node already runs Ray from this project's
    synced environment (docs/scale.md), so the workers need no environment of their own."""
    os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0")


TOKEN_FIX = (
    "this machine needs the cluster's token: copy the head's ~/.ray/auth_token to ~/.ray/auth_token here, "
    "or set RAY_AUTH_TOKEN_PATH to a copy (docs/scale.md, Token authentication)"
)


def _auth_reason(err: Exception) -> str:
    """Ray's own reason (no token, a wrong one, an unreadable RAY_AUTH_TOKEN_PATH, a mode mismatch),
    without the generic advice Ray appends to every such error: hapticlog's TOKEN_FIX replaces it."""
    reason = str(err).splitlines()[0].partition(" To connect to a cluster")[0].strip()
    return reason.removesuffix(".") or type(err).__name__


def _run_block[T, R](fn: Callable[[T], R], items: list[T]) -> list[R]:
    return [fn(item) for item in items]


def check_reachable(address: str) -> None:
    """Refuse at once an address where no Ray head listens: ray.init would wait minutes on it.
    Ray resolves "auto" (the cluster this machine started last) and "host:port" itself; a Ray
    Client address (ray://) and "local" (start a private Ray here) are left to ray.init."""
    from ray._private.services import canonicalize_bootstrap_address

    if address.startswith("ray://"):
        return
    try:
        resolved = canonicalize_bootstrap_address(address)
    except (ConnectionError, ValueError) as err:
        raise HapticlogError(f"--ray {address}: {str(err).splitlines()[0]}") from None
    if resolved is None:
        return
    host, _, port = resolved.rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except (OSError, ValueError) as err:
        raise HapticlogError(
            f"--ray {address}: no Ray cluster answers at {resolved} ({err}); start one with `ray start --head` "
            "or give the head's address"
        ) from None


@contextlib.contextmanager
def ray_session(address: str) -> Iterator[None]:
    """Connected to the Ray cluster at `address` for the duration (reusing a connection this
    process already has, which is then left open). A bad address: HapticlogError, one line."""
    _ray_settings()
    import ray

    if ray.is_initialized():
        yield
        return
    check_reachable(address)
    try:
        # log_to_driver=False: workers' output (PyBullet's banners) stays in the cluster's logs; a
        # failing task's error still comes back through ray.get.
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    except ray.exceptions.AuthenticationError as err:  # before ConnectionError, which it subclasses
        raise HapticlogError(f"--ray {address}: {_auth_reason(err)}; {TOKEN_FIX}") from None
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise HapticlogError(f"--ray {address}: {str(err).splitlines()[0]}") from None
    try:
        yield
    finally:
        ray.shutdown()


def ordered_map[T, R](
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    address: str,
    block: int = DEFAULT_BLOCK,
    max_retries: int = DEFAULT_RETRIES,
    window: int | None = None,
    cpus_per_task: int = 1,
) -> Iterator[R]:
    """Yield fn(item) for each item, in input order, computed as Ray tasks of `block` items on
    the cluster at `address`, each task holding `cpus_per_task` of the cluster's CPUs (Ray sets
    OMP_NUM_THREADS to match, e.g. for a torch training). At most `window` blocks are in flight
    (default: twice the tasks the cluster runs at once). Closing the iterator early cancels what
    is still queued."""
    if block < 1:
        raise HapticlogError(f"--ray block size must be at least 1, got {block}")
    _ray_settings()
    import ray

    with ray_session(address):
        task: Any = ray.remote(_run_block).options(max_retries=max_retries, num_cpus=cpus_per_task)
        if window is None:
            window = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)) // cpus_per_task)
        blocks = (list(b) for b in itertools.batched(items, block))
        pending: deque[Any] = deque(task.remote(fn, b) for b in itertools.islice(blocks, window))
        try:
            while pending:
                try:
                    results = ray.get(pending.popleft())
                except ray.exceptions.RayTaskError as err:
                    raise err.cause from None  # fn's own exception, e.g. a HapticlogError, as locally
                except ray.exceptions.RayError as err:  # worker or node lost more than max_retries times
                    raise HapticlogError(
                        f"--ray: a block of work failed {max_retries + 1} times: {str(err).splitlines()[0]}"
                    ) from None
                pending.extend(task.remote(fn, b) for b in itertools.islice(blocks, 1))
                yield from results
        finally:
            for ref in pending:
                ray.cancel(ref)


@contextlib.contextmanager
def local_cluster(nodes: int = 2, cpus: int = 1) -> Iterator[Any]:
    """A real Ray cluster of `nodes` nodes on this machine (Ray's `cluster_utils.Cluster`), bound
    to 127.0.0.1, yielded, then shut down with all its processes: for tests and scripts/bench_scale.py.

    Call it before Ray is imported in this process: the environment variables set here make Ray
    (in this process and in drivers started from it) resolve 127.0.0.1 to itself rather than to
    the machine's network address, and keep its usage statistics off.
    """
    _ray_settings()
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # a test cluster reports nowhere
    # Ray starts its workers at niceness 15 (its worker_niceness), so on a shared machine, e.g. CI's
    # two cores beside another test worker, a block waits behind every normal-priority process: the
    # cluster module took 647 s there instead of ~200 s. This cluster's workers compete as equals
    # with the local pool they are compared with; a cluster started with `ray start` keeps Ray's 15.
    os.environ.setdefault("RAY_worker_niceness", "0")
    from ray.cluster_utils import Cluster

    # Token auth off: it would write ~/.ray/auth_token; this cluster only listens on loopback.
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": cpus, "node_ip_address": "127.0.0.1"},
        enable_token_auth=False,
    )
    try:
        for _ in range(nodes - 1):
            cluster.add_node(num_cpus=cpus, node_ip_address="127.0.0.1")
        cluster.wait_for_nodes()
        yield cluster
    finally:
        cluster.shutdown()  # type: ignore[no-untyped-call]  # unannotated in ray.cluster_utils
