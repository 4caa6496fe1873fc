"""The Ray back end of :mod:`serow_lcd.pipeline.engine` (``--backend ray``; ``pip install 'serow-lcd[ray]'``).

Without an address, ``ray.init`` starts Ray on this machine with ``workers`` CPUs, every Ray server bound to
the loopback interface, no dashboard and no usage reporting. With one (``auto``, ``HOST:PORT``), it joins
that cluster, whose nodes must have serow-lcd installed. Each log is read once by a task pinned to the
driver's node (where the files are), and the parsed :class:`serow_lcd.log.Log` stays in the object store,
from which every run takes it (a node fetches it once); run outputs come back as bytes.
"""
from __future__ import annotations

import os

from ..errors import ConfigError


def _import_ray(local: bool):
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports sent anywhere
    if local:
        # Ray then takes the loopback address as the node's: its servers listen on 127.0.0.1 only
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    try:
        import ray
    except ModuleNotFoundError:
        raise ConfigError("--backend ray needs Ray: pip install 'serow-lcd[ray]'") from None
    if local:
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = False  # when ray was imported before the variable was set
    return ray


_REMOTE = {}


def _remotes(ray):
    """The remote functions, defined once per process."""
    if _REMOTE:
        return _REMOTE

    @ray.remote(num_cpus=1)
    def read(path, robot):
        # absolute imports: the function travels by value
        from serow_lcd.pipeline.run import load_log

        return load_log(path, robot)[0]

    @ray.remote(num_cpus=1, max_retries=0)
    def execute(task, log):
        from serow_lcd.pipeline.engine import _one_thread, execute_detached

        _one_thread()

        return execute_detached(task, log=log)

    _REMOTE.update(read=read, execute=execute)
    return _REMOTE


class RayBackend:
    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None):
        self.address = address
        ray = _import_ray(local=not address)
        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            kw = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR",
                  "configure_logging": True}
            if address:
                ray.init(address=address, **kw)
            else:
                ray.init(num_cpus=int(workers or os.cpu_count() or 1), **kw)
            self.started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = int(workers) if workers else cpus
        self.in_flight = max(1, min(self.workers, cpus)) * 2

    def run(self, tasks: list, on_start, on_done) -> None:
        from dataclasses import asdict

        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from .engine import one_line

        ray = self.ray
        fn = _remotes(ray)
        here = NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=True)
        left = {}  # log group -> tasks not finished (its object is dropped after the last)
        for t in tasks:
            if t.kind == "run":
                left[t.group] = left.get(t.group, 0) + 1
        logs = {}
        pending = list(tasks)
        flying = {}
        try:
            while pending or flying:
                while pending and len(flying) < self.in_flight:
                    t = pending.pop(0)
                    log_ref = None
                    if t.kind == "run":
                        if t.group not in logs:
                            logs[t.group] = fn["read"].options(scheduling_strategy=here).remote(
                                t.spec["log"], t.spec["robot"])
                        log_ref = logs[t.group]
                    flying[fn["execute"].remote(asdict(t), log_ref)] = t
                    on_start(t.key)
                done, _ = ray.wait(list(flying), num_returns=1, timeout=0.5)
                for ref in done:
                    t = flying.pop(ref)
                    try:
                        rec = ray.get(ref)
                    except ray.exceptions.RayTaskError as e:
                        cause = getattr(e, "cause", None)
                        rec = {"key": t.key, "kind": t.kind, "label": t.label, "status": "failed",
                               "error": one_line(cause) if cause is not None else one_line(e),
                               "metrics": None, "warnings": [], "info": {}}
                    except ray.exceptions.RayError as e:  # a worker or node died
                        rec = {"key": t.key, "kind": t.kind, "label": t.label, "status": "failed",
                               "error": f"ray: {one_line(e)}", "metrics": None, "warnings": [], "info": {}}
                    on_done(t.key, rec)
                    if t.kind == "run":
                        left[t.group] -= 1
                        if left[t.group] == 0:
                            logs.pop(t.group, None)
        except BaseException:
            for ref in flying:
                ray.cancel(ref, force=True)
            raise

    def close(self) -> None:
        if self.started and self.ray.is_initialized():
            self.ray.shutdown()
            self.started = False
