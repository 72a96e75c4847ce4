"""Scenes as Ray tasks: `pickfirst sim datagen --ray ADDRESS` (Ray is the optional extra `ray`).

Why Ray: a data set of thousands of scenes wants more than one machine, and each scene is
already a pure function of its `SceneJob` (its seed, split, index and settings), so a
scene is one Ray task and the files cannot depend on where or in which order it ran. The
per-process path (`--workers`) stays the default; nothing imports ray without `--ray`.

ADDRESS: "local" starts a Ray instance on this machine (its CPUs, or `num_cpus`); any
other value is handed to `ray.init(address=...)`: "auto" joins the cluster this machine
is part of, "ray://HEAD:10001" a remote one. Every node writes its scenes' files under
the job's `out` folder itself, so on a cluster `out` must be a path every node mounts
(NFS or the like) and every node needs pickfirst installed; a scene that fails raises
here, with the remote traceback, and the pending ones are cancelled.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from sim.datagen.config import SceneJob


class RayUnavailable(RuntimeError):
    """Ray is not installed here."""


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--ray needs Ray: pip install 'pickfirst[ray]' (or ray==2.61.0)") from None
    return ray


def run_on_ray(jobs: Sequence[SceneJob], address: str, scene: Callable[[SceneJob], Any],
               finished: Callable[[Any], None], num_cpus: int | None = None) -> None:
    """Run `scene(job)` for every job as a Ray task; `finished(result)` here as each ends."""
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        if address == "local":
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(scene)
        pending = [task.remote(job) for job in jobs]
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    finished(ray.get(ref))  # a task's exception is raised here
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()
