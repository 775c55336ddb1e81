"""`RayVectorEnv`: a gymnasium vector env whose N envs are Ray actors spread over a cluster.

Env k is made on its actor as the in-process vector env makes it (`worker_env`: seed
`config.seed + 1000 k`, the same episode set), so for a seed the two give the same steps. Each
`step` sends every actor its action and gathers (obs, reward, ..., autoreset) back; frames come
through Ray's object store as numpy arrays. An actor lost with its node is replaced by a new one
(on any node with room) and `EnvWorkersLost` is raised: the caller restores every env to a saved
`state` (`set_attr("state", ...)`) and collects that rollout again.
"""

from __future__ import annotations

from objnav_data.env.config import EnvConfig
from objnav_data.env.vector import BatchedVectorEnv, autoreset_step, worker_env
from objnav_data.ray_cluster import actor_maker, connect, kill_actors, lost_worker_errors, node_of_current_worker


MAX_ATTEMPTS = 20  # tries at a start-up or reset while workers keep being lost


class EnvWorkersLost(RuntimeError):
    """Env actors died mid-rollout (replaced already): restore the envs' states and collect again."""


class EnvWorker:
    """One env on a Ray actor."""

    def __init__(self, config: EnvConfig, k: int) -> None:
        self.env = worker_env(config, k)
        self.node = node_of_current_worker()

    def spaces(self) -> tuple:
        return self.env.observation_space, self.env.action_space, self.node

    def reset(self, seed, options):
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        return autoreset_step(self.env, action)

    def get_attr(self, name: str):
        return getattr(self.env, name)

    def set_attr(self, name: str, value) -> None:
        setattr(self.env, name, value)

    def close(self) -> None:
        self.env.close()


class RayVectorEnv(BatchedVectorEnv):
    """N ObjectNav envs as Ray actors behind one `step(actions)` (autoreset SAME_STEP)."""

    recoverable = True  # a lost actor is replaced; the rollout is collected again (EnvWorkersLost)

    def __init__(self, config: EnvConfig, n: int, address: str = "", log=None) -> None:
        self._ray = connect(address)
        self._lost = lost_worker_errors()
        self._make = actor_maker(EnvWorker, n)
        self.config, self.log = config, log or (lambda line: None)
        self.actors = [self._new_actor(k) for k in range(n)]
        spaces = self._retrying(lambda: self._gather([a.spaces.remote() for a in self.actors]))
        self.envs = []  # the envs live on the actors
        self._allocate(n, spaces[0][0], spaces[0][1])

    def _new_actor(self, k: int):
        return self._make(self.config, k)

    def _gather(self, refs: list) -> list:
        try:
            return self._ray.get(refs)
        except self._lost as exc:
            dead = []
            for k, ref in enumerate(refs):  # which actors are gone: their calls fail, the others answer
                try:
                    self._ray.get(ref)
                except self._lost:
                    dead.append(k)
            for k in dead:
                kill_actors([self.actors[k]])
                self.actors[k] = self._new_actor(k)
            self.log(f"{len(dead)} env worker(s) lost ({type(exc).__name__}); replaced on the cluster")
            raise EnvWorkersLost(f"env workers {dead} lost") from None

    def _retrying(self, call):
        """`call()` again after lost workers were replaced (placement onto a node that is dying can
        fail more than once); for calls that are whole again when repeated (start-up, reset)."""
        for _ in range(MAX_ATTEMPTS - 1):
            try:
                return call()
            except EnvWorkersLost:
                continue
        return call()

    def _reset_all(self, seeds: list, options: dict | None) -> list[tuple[dict, dict]]:
        # a reset of every env is whole again when repeated: retried here, not by the caller
        return self._retrying(lambda: self._gather([a.reset.remote(s, options) for a, s in zip(self.actors, seeds)]))

    def _step_all(self, actions) -> list[tuple]:
        return self._gather([a.step.remote(int(x)) for a, x in zip(self.actors, actions)])

    def get_attr(self, name: str) -> tuple:
        return tuple(self._gather([a.get_attr.remote(name) for a in self.actors]))

    def set_attr(self, name: str, values) -> None:
        self._gather([a.set_attr.remote(name, v) for a, v in zip(self.actors, values)])

    def node_ids(self) -> list[str]:
        """The node each env runs on (now: replaced actors may have moved)."""
        return [s[2] for s in self._gather([a.spaces.remote() for a in self.actors])]

    def close_extras(self, **kwargs) -> None:
        kill_actors(self.actors)
