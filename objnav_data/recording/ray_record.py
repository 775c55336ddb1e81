"""`objnav-record --backend ray`: record workers as Ray actors spread over a cluster's nodes.

Each actor holds an env and writes its episode files itself into the recording directory (a path
every node sees); the driver hands out one episode at a time, collects the index rows and owns
the index. An episode is a pure function of (seed, seq, k) (`episode_job.record_episode`), so when an
actor or its node dies the episodes it had in flight are given to another actor and re-run from
their seeds, its half-written `.part` overwritten; an episode whose file was already finished is
read back, not written again. A lost actor is replaced.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

from objnav_data.env import EnvConfig, make_env
from objnav_data.ray_cluster import actor_maker, connect, kill_actors, lost_worker_errors, node_of_current_worker
from objnav_data.recording.episode_job import record_episode
from objnav_data.recording.writer import RecordingWriter

IN_FLIGHT = 2  # episodes queued per actor: the next one starts while the driver takes in the last


class RayRecordingInterrupted(KeyboardInterrupt):
    """Ctrl-C in `record_on_ray`, after the episodes in flight ended: the index rows of every
    episode finished (their files whole)."""

    def __init__(self, rows: list[dict]) -> None:
        super().__init__(len(rows))
        self.rows = rows


class RecordWorker:
    """One env and its episode writer, on whichever node Ray places it."""

    def __init__(self, config, env_cfg: EnvConfig) -> None:
        self.config = config
        self.writer = RecordingWriter(config.out, config.recorder_options(), index_every=0)
        self.writer.start()  # a writer process's child starts while the env's scenes are made
        self.env = make_env(env_cfg)
        self.node = node_of_current_worker()

    def node_id(self) -> str:
        return self.node

    def episode(self, seq: int, k: int) -> tuple[dict, str, float]:
        """(index row, node id, seconds) of one episode, its file complete on return."""
        t0 = time.perf_counter()
        row = record_episode(self.config, self.env, self.writer, seq, k)
        self.writer.drain()
        return row, self.node, time.perf_counter() - t0

    def close(self) -> None:
        self.writer.shutdown()
        self.env.close()


def _finished_row(out: Path, seq: int) -> dict | None:
    """The index row of an episode whose file a lost actor had finished (renamed from .part)."""
    from objnav_data.recording.reader import index_row

    for path in sorted((out / "episodes").glob(f"{seq:06d}_*.mcap")):
        try:
            row = index_row(path, out)
        except Exception:  # damaged: re-record it
            return None
        return row if row["status"] == "complete" else None
    return None


def _whole_rows(out: Path, taken: dict[int, dict]) -> dict[int, dict]:
    """Index rows of the whole episode files whose rows the driver has not taken, by sequence number."""
    found = {}
    for path in (out / "episodes").glob("*.mcap"):
        seq = int(path.name.split("_", 1)[0])
        if seq not in taken and (row := _finished_row(out, seq)) is not None:
            found[seq] = row
    return found


def record_on_ray(config, env_cfg: EnvConfig, plan: list[tuple[int, int]], progress, log) -> tuple[list[dict], dict]:
    """The index rows of every planned episode, recorded by `config.workers` actors; and per node
    (episodes, steps, seconds spent in episodes)."""
    ray = connect(config.ray_address)
    lost = lost_worker_errors()
    make = actor_maker(RecordWorker, config.workers)

    def new_actor():
        return make(config, env_cfg)

    actors = [new_actor() for _ in range(config.workers)]
    todo = deque(plan)
    inflight: dict = {}  # ref -> (actor, job)
    load = {a: 0 for a in actors}
    rows: dict[int, dict] = {}
    nodes: dict[str, dict] = {}

    def feed(actor) -> None:
        while todo and load[actor] < IN_FLIGHT:
            job = todo.popleft()
            inflight[actor.episode.remote(*job)] = (actor, job)
            load[actor] += 1

    def take(seq: int, row: dict, node: str, seconds: float) -> None:
        if seq in rows:  # never counted twice
            return
        rows[seq] = row
        progress(row["steps"], row["success"], row["spl"])
        n = nodes.setdefault(node, {"episodes": 0, "steps": 0, "seconds": 0.0})
        n["episodes"] += 1
        n["steps"] += row["steps"]
        n["seconds"] += seconds

    def replace_lost(actor, job, exc) -> None:
        """The actor (or its node) is gone: its episodes go back in front, a new actor takes its place;
        an episode whose file it had finished is kept as it is."""
        jobs = [job] + [j for a, j in inflight.values() if a is actor]
        for ref in [r for r, (a, _) in inflight.items() if a is actor]:
            del inflight[ref]
        del load[actor]
        log(f"a record worker was lost ({type(exc).__name__}); {len(jobs)} episode(s) in flight re-run from "
            "their seeds on a new worker")
        for j in reversed(jobs):
            found = _finished_row(Path(config.out), j[0])
            if found is not None:
                take(j[0], found, "lost_worker", 0.0)  # finished on a node since gone
            else:
                todo.appendleft(j)
        load[new_actor()] = 0

    try:
        ray.get([a.node_id.remote() for a in actors])  # every env built: rates count from here
        progress(None)
    except lost:
        pass  # a worker lost while starting: the loop below replaces it
    for a in actors:
        feed(a)
    try:
        while inflight or todo:
            done, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0) if inflight else ([], [])
            for ref in done:
                if ref not in inflight:  # dropped with its lost actor
                    continue
                actor, job = inflight.pop(ref)
                load[actor] -= 1
                try:
                    row, node, seconds = ray.get(ref)
                except lost as exc:
                    replace_lost(actor, job, exc)
                    continue
                take(job[0], row, node, seconds)
            for a in list(load):
                feed(a)
    except KeyboardInterrupt:  # no more episodes handed out; those handed out end, and are kept
        log("interrupted: waiting for the episodes in flight to end (Ctrl-C again: stop now, they are cut)")
        try:
            # an actor runs its calls in order: one more returns once every episode handed to it has
            # ended, those the interrupt caught between their hand-out and their bookkeeping too
            for ref in [a.node_id.remote() for a in load]:
                try:
                    ray.get(ref)
                except lost:  # the actor is gone: its cut episode stays a .part for repair
                    pass
        except KeyboardInterrupt:
            pass
        rows.update(_whole_rows(Path(config.out), rows))
        raise RayRecordingInterrupted([rows[seq] for seq, _ in plan if seq in rows]) from None
    finally:
        kill_actors(list(load))
    return [rows[seq] for seq, _ in plan], nodes
