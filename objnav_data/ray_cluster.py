"""Ray: connecting to a cluster and the errors that mean a worker (or its node) was lost.

`pip install '.[ray]'`. `connect(address)` joins the cluster at `address` (`ray start --head` prints
it) or, with an empty address, starts a Ray instance on this machine; the driver (this process)
keeps the learner, the index and the progress, the actors do the env work.
"""

from __future__ import annotations

from objnav_data.errors import ObjnavError

BACKENDS = ("local", "ray")


def ray_module():
    """The `ray` package, or one line saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ObjnavError("--backend ray needs Ray: pip install 'objnav[ray]'") from None
    return ray


def connect(address: str = ""):
    """Ray, initialised once per driver: the cluster at `address`, or a local instance."""
    ray = ray_module()
    if not ray.is_initialized():
        try:
            ray.init(address=address or None, include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
        except ConnectionError as exc:
            if "token" in str(exc).lower():  # Ray 2.61 starts clusters with token authentication
                raise ObjnavError(f"--ray-address {address}: the cluster asks for its authentication token and this "
                                  "machine has none for it; put the head node's `ray get-auth-token` in "
                                  "~/.ray/auth_token or in RAY_AUTH_TOKEN here") from None
            raise ObjnavError(f"--ray-address {address}: no Ray cluster there ({str(exc).splitlines()[0]}); "
                              "start one with `ray start --head` and pass the address it prints") from None
    return ray


def cpus_per_worker(workers: int) -> float:
    """CPUs each of `workers` actors asks for: one, or an equal share where the cluster has fewer
    CPUs than workers (so 32 env workers run on a 2-core machine, as 32 local processes would)."""
    total = float(ray_module().cluster_resources().get("CPU", 1.0))
    return min(1.0, total / max(workers, 1))


def actor_maker(cls: type, workers: int):
    """A function making `cls` actors spread over the nodes, each with its CPU share, never restarted
    by Ray (the caller replaces a lost one and re-runs its work from seeds or a saved state)."""
    remote = ray_module().remote(num_cpus=cpus_per_worker(workers), max_restarts=0)(cls)
    return lambda *args: remote.options(scheduling_strategy="SPREAD").remote(*args)


def kill_actors(actors) -> None:
    """End every actor; those gone with their node already are skipped."""
    ray = ray_module()
    for a in actors:
        try:
            ray.kill(a, no_restart=True)
        except Exception:  # gone with its node: nothing to end
            pass


def lost_worker_errors() -> tuple[type, ...]:
    """The exceptions a call raises when its actor or the actor's node died."""
    rex = ray_module().exceptions
    names = ("RayActorError", "ActorDiedError", "ActorUnavailableError", "WorkerCrashedError", "NodeDiedError",
             "ObjectLostError", "OwnerDiedError")
    return tuple(getattr(rex, n) for n in names if hasattr(rex, n))


def node_of_current_worker() -> str:
    """The node id (hex) this code runs on, inside an actor."""
    import ray

    return ray.get_runtime_context().get_node_id()
