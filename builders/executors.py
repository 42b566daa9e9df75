"""The Ray executor (``pip install 'egotraj[ray]'``): the same per-clip function, on a Ray cluster.

Uses an existing ``ray.init`` if there is one, else starts a local one with ``num_cpus=workers``.
"""

from __future__ import annotations

from egotraj_data.errors import MissingExtraError


def run_ray(fn, args: list[tuple], workers: int):
    """Yield ``fn(*a)`` for every ``a`` in ``args`` as the Ray tasks finish (one CPU each)."""
    try:
        import ray
    except ImportError as e:
        raise MissingExtraError("the Ray executor needs: pip install 'egotraj[ray]'") from e
    started = False
    if not ray.is_initialized():
        ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = [remote.remote(*a) for a in args]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()
