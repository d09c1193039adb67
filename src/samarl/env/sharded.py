"""A batch of worlds split across worker processes, one `TrackingEnv` per CPU core.

`make_env(..., workers=W)` builds a `ShardedEnv`: the B worlds are cut into W contiguous shards
(sizes differing by at most one), each stepped by a `TrackingEnv`: shard 0 in the calling
process, the others each in a worker process of their own. The results are put back together,
so the object behaves like one `TrackingEnv` of B worlds towards the algorithms
(`BatchedMultiAgentEnv`: `spec`, `num_envs`, `device`, `reset`, `step`, `state_dict`,
`load_state_dict`).

Why processes: one environment step at B = 1024 runs a few thousand torch operators, most of
them on [B, N] tensors below torch's intra-op grain size, so a second intra-op thread helps little
and, on a machine whose other core is busy, makes every operator wait for it (docs/performance.md,
"Threads on a shared machine"). Whole shards in separate processes synchronise once per step.

What differs from one `TrackingEnv` of B worlds:

- Shard w draws from its own generator, seeded with `independent_seeds(seed, W)[w]`, so a sharded run is
  reproducible for a given (seed, W) but is not the run of `make_env(..., workers=1)` with that
  seed. Shard w equals, bit for bit, `make_env(num_envs=B_w, seed=independent_seeds(seed, W)[w])` given
  the same rows of actions (tests/env/test_sharded.py).
- Only the policy interface is there: the world's internals (`env.worlds.auv`, `env.worlds.track`, ...) live in
  the workers, so what reads them, such as the scripted controller, needs `workers=1`.
- CPU only: on a GPU one process already runs the whole batch in parallel.

The W - 1 workers are started with the `spawn` method (a fresh interpreter each, a few seconds) and
stopped by `close()`, by leaving a `with` block, or when the object is garbage-collected. As with
any `spawn` process, a script that builds one must do so under `if __name__ == "__main__":`.

It can pay at large B only, and only where the cores scale and are free: on the 2-core machines
measured, two processes gained over one at 12v4 and 48v16 with B of 256 and more when the second
core was free, and lost at 4v2, at small B and with another job on the second core
(docs/performance.md, "Results"; docs/performance-history.md, "Worker processes", has every run).

Actions travel through a shared-memory buffer, results through one shared-memory buffer per
worker (`_Arena`); the pipes carry only commands and the layout of each result.
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from typing import Any

import torch
import torch.multiprocessing as mp

from samarl.env.seeding import independent_seeds
from samarl.env.spec import StepResult, as_actions, batch_size
from samarl.execution.mapper import ACTION_DIM
from samarl.processes import exit_with_parent

_START_TIMEOUT_S = 300.0  # a worker imports torch and samarl and builds its shard
# How long a process polls its pipe before it blocks on it (the default of `spin_s`). A process
# that blocks for the few milliseconds between two steps lets its core idle; polling through short
# gaps keeps the cores busy, and blocking after this long keeps a worker from burning a core while
# the caller does something else (a learner's update). The benchmark shows no gain from it beyond
# its noise (docs/performance-history.md, "Worker processes"); 0 turns it off.
SPIN_S = 0.02


def _wait(conn, spin_s: float, timeout: float | None = None) -> bool:
    """Whether `conn` has a message within `timeout` seconds (None: wait as long as it takes),
    polling for up to `spin_s` before blocking."""
    spin = min(spin_s, math.inf if timeout is None else timeout)
    deadline = time.perf_counter() + spin
    while time.perf_counter() < deadline:
        if conn.poll(0):
            return True
    return conn.poll(None if timeout is None else max(0.0, timeout - spin))


def shard_sizes(num_envs: int, workers: int) -> list[int]:
    """B worlds in W contiguous shards, the first B mod W one world larger."""
    base, extra = divmod(num_envs, workers)
    return [base + (w < extra) for w in range(workers)]


def _worker(
    conn, cfg, num_envs: int, seed: int, autoreset: bool, actions: torch.Tensor, rows: slice, spin_s: float
) -> None:
    """Serve one shard: build its `TrackingEnv`, then answer (command, argument) messages with
    ("ok", payload) or ("error", traceback text) until told to close. A reset or step answers with
    its result packed into this worker's shared-memory arena (`_Arena.pack`)."""
    exit_with_parent()  # a killed caller leaves no worker behind
    torch.set_num_threads(1)
    try:
        from samarl.env.tracking_env import TrackingEnv

        env = TrackingEnv(cfg, num_envs=num_envs, device="cpu", seed=seed, autoreset=autoreset)
        conn.send(("ok", {"spec": env.spec, "n_agents": env.n_agents, "n_targets": env.n_targets}))
    except Exception:  # noqa: BLE001 - reported to the parent, which raises
        conn.send(("error", traceback.format_exc()))
        return
    arena = _Arena()
    while True:
        try:
            _wait(conn, spin_s)
            command, argument = conn.recv()
        except EOFError:  # the parent is gone
            return
        if command == "close":
            conn.send(("ok", None))
            return
        try:
            if command == "reset":
                payload = arena.pack(env.reset(seed=argument))
            elif command == "step":
                payload = arena.pack(env.step(actions[rows]))
            elif command == "state_dict":
                payload = env.state_dict()
            elif command == "load_state_dict":
                payload = env.load_state_dict(argument)
            else:
                raise ValueError(f"unknown command {command!r}")
            conn.send(("ok", payload))
        except Exception:  # noqa: BLE001
            conn.send(("error", traceback.format_exc()))


class _Arena:
    """A worker's results in one shared-memory byte buffer, so a step sends only a small
    description through the pipe; torch's own pickling of each tensor into fresh shared memory
    cost more than the step itself at small B in a trial.

    `pack(tree)` copies every tensor of a result (a `StepResult` with its nested info dicts) into
    the buffer, 64-byte aligned, and returns (layout, buffer if it is new else None); `unpack`
    rebuilds the tree from the layout as views of the buffer, valid until the worker's next pack.
    """

    ALIGN = 64

    def __init__(self) -> None:
        self.buffer = torch.empty(0, dtype=torch.uint8)

    def pack(self, tree: Any) -> tuple[Any, torch.Tensor | None]:
        tensors: list[torch.Tensor] = []
        layout = _describe(tree, tensors)
        offsets, end = [], 0
        for t in tensors:
            offsets.append(end)
            end += -(-t.numel() * t.element_size() // self.ALIGN) * self.ALIGN
        fresh = None
        if end > self.buffer.numel():
            self.buffer = fresh = torch.empty(max(2 * end, 1 << 20), dtype=torch.uint8).share_memory_()
        for t, offset in zip(tensors, offsets):
            _view(self.buffer, offset, t.dtype, t.shape).copy_(t)
        return (layout, [(t.dtype, tuple(t.shape), o) for t, o in zip(tensors, offsets)]), fresh

    @staticmethod
    def unpack(buffer: torch.Tensor, packed: tuple[Any, list]) -> Any:
        layout, specs = packed
        return _rebuild(layout, [_view(buffer, offset, dtype, shape) for dtype, shape, offset in specs])


def _view(buffer: torch.Tensor, offset: int, dtype: torch.dtype, shape: tuple[int, ...]) -> torch.Tensor:
    n = math.prod(shape) * torch.empty(0, dtype=dtype).element_size()
    return buffer[offset : offset + n].view(dtype).view(shape)


def _describe(x: Any, tensors: list[torch.Tensor]) -> tuple:
    """x with every tensor replaced by its index in `tensors` (appended)."""
    if isinstance(x, torch.Tensor):
        tensors.append(x)
        return ("tensor", len(tensors) - 1)
    if isinstance(x, StepResult):
        return ("result", {f.name: _describe(getattr(x, f.name), tensors) for f in dataclasses.fields(x)})
    if isinstance(x, dict):
        return ("dict", {k: _describe(v, tensors) for k, v in x.items()})
    return ("value", x)


def _rebuild(node: tuple, tensors: list[torch.Tensor]) -> Any:
    kind, content = node
    if kind == "tensor":
        return tensors[content]
    if kind == "result":
        return StepResult(**{k: _rebuild(v, tensors) for k, v in content.items()})
    if kind == "dict":
        return {k: _rebuild(v, tensors) for k, v in content.items()}
    return content


class ShardedEnv:
    """B worlds of one scenario in W shards, shard 0 in this process and the others in worker
    processes; see the module docstring."""

    def __init__(
        self,
        cfg,
        num_envs: int,
        workers: int,
        seed: int | None = None,
        autoreset: bool = False,
        device: str | torch.device = "cpu",
        spin_s: float = SPIN_S,
    ):
        num_envs = batch_size(num_envs)
        if workers < 2:
            raise ValueError(
                f"workers={workers}: a ShardedEnv needs at least 2 (make_env builds one TrackingEnv for 1)"
            )
        if num_envs < workers:
            raise ValueError(f"num_envs={num_envs} is smaller than workers={workers}: every worker needs a world")
        if not spin_s >= 0:
            raise ValueError(f"spin_s={spin_s}: the seconds a process polls before it blocks must be 0 or more")
        if torch.device(device).type != "cpu":
            raise ValueError(f"device={device}: worker processes shard a CPU batch; on a GPU use workers=1")
        from samarl.env.tracking_env import TrackingEnv

        self.cfg = cfg
        self.num_envs = num_envs
        self.workers = workers
        self.device = torch.device("cpu")
        self.autoreset = autoreset
        self.spin_s = float(spin_s)
        self.sizes = shard_sizes(num_envs, workers)
        self.starts = [sum(self.sizes[:w]) for w in range(workers)]
        self.seed = int(seed) if seed is not None else int(torch.randint(2**31, (1,)).item())
        seeds = independent_seeds(self.seed, workers)
        self.n_agents = cfg.episode.n_auvs
        self._actions = torch.zeros(num_envs, self.n_agents, ACTION_DIM).share_memory_()
        # Shard 0 is stepped here, in the calling process, while the others step theirs: W shards
        # keep W cores busy with W - 1 extra processes.
        self._local = TrackingEnv(cfg, num_envs=self.sizes[0], device="cpu", seed=seeds[0], autoreset=autoreset)
        self._conns, self._procs = [], []
        self._arenas = [torch.empty(0, dtype=torch.uint8)] * workers  # each worker's result buffer (shard 0: none)
        ctx = mp.get_context("spawn")
        try:
            for w in range(1, workers):
                parent, child = ctx.Pipe()
                rows = slice(self.starts[w], self.starts[w] + self.sizes[w])
                proc = ctx.Process(
                    target=_worker,
                    args=(child, cfg, self.sizes[w], seeds[w], autoreset, self._actions, rows, self.spin_s),
                    daemon=True,
                    name=f"samarl-shard-{w}",
                )
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            self._gather(timeout=_START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise
        self.spec = self._local.spec
        self.n_targets = self._local.n_targets
        self.dt = self._local.dt
        self.max_steps = self._local.max_steps

    # ------------------------------------------------------------------ the policy interface
    def reset(self, seed: int | None = None) -> StepResult:
        """Reset every world; `seed` reseeds every shard (with `independent_seeds(seed, W)`)."""
        seeds = independent_seeds(int(seed), self.workers) if seed is not None else [None] * self.workers
        return self._merge(self._results(self._call("reset", seeds)))

    def step(self, actions: torch.Tensor) -> StepResult:
        self._actions.copy_(as_actions(actions, self.num_envs, self.spec))
        return self._merge(self._results(self._call("step", [None] * self.workers)))

    def state_dict(self) -> dict[str, Any]:
        """Every shard's `TrackingEnv.state_dict()`, with the sharding it belongs to."""
        return {
            "workers": self.workers,
            "sizes": list(self.sizes),
            "shards": self._call("state_dict", [None] * self.workers),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("sizes") != list(self.sizes):
            raise ValueError(f"the state holds shards of sizes {state.get('sizes')}, this environment has {self.sizes}")
        self._call("load_state_dict", state["shards"])

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []

    def __enter__(self) -> "ShardedEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_procs", None):
            self.close()

    def __getattr__(self, name: str):
        # Reached only for names the object lacks: the world's internals stay in the workers.
        if name.startswith("__") or name in ("_conns", "_procs"):
            raise AttributeError(name)
        raise AttributeError(
            f"ShardedEnv has no {name!r}: the worlds live in {self.__dict__.get('workers', 'several')} worker "
            f"processes, which expose only reset/step/state_dict/load_state_dict; use workers=1 for the internals"
        )

    # ------------------------------------------------------------------ messages
    def _call(self, command: str, arguments: list) -> list:
        """Run `command` on every shard, shard w with arguments[w]: the workers' first, then shard 0
        here; the answers in shard order. Every worker's answer is read before anything is raised,
        so the pipes stay in step."""
        if not self._conns:
            raise RuntimeError("this ShardedEnv is closed")
        for conn, argument in zip(self._conns, arguments[1:]):
            conn.send((command, argument))
        local, error = None, None
        try:
            if command == "step":
                local = self._local.step(self._actions[: self.sizes[0]])
            elif command == "reset":
                local = self._local.reset(seed=arguments[0])
            elif command == "state_dict":
                local = self._local.state_dict()
            else:
                local = self._local.load_state_dict(arguments[0])
        except Exception as exc:  # noqa: BLE001 - raised once the workers have answered
            error = exc
        answers = self._gather()
        if error is not None:
            raise error
        return [local] + answers

    def _gather(self, timeout: float | None = None) -> list:
        """Every worker's answer, in shard order (shards 1 to W - 1); raises if one failed or died
        (after reading all of them)."""
        answers, failures = [], []
        for w, (conn, proc) in enumerate(zip(self._conns, self._procs), start=1):
            try:
                if not _wait(conn, self.spin_s, timeout):
                    raise TimeoutError(f"no answer within {timeout:g} s")
                status, payload = conn.recv()
            except (EOFError, OSError, TimeoutError) as exc:
                failures.append(
                    f"worker of shard {w} ({self.sizes[w]} worlds) stopped: {exc!r}, exit code {proc.exitcode}"
                )
                answers.append(None)
                continue
            if status == "error":
                failures.append(
                    f"shard {w} (worlds {self.starts[w]}..{self.starts[w] + self.sizes[w] - 1}) failed:\n{payload}"
                )
            answers.append(payload)
        if failures:
            raise RuntimeError("\n".join(failures))
        return answers

    # ------------------------------------------------------------------ results
    def _results(self, answers: list) -> list[StepResult]:
        """Shard 0's result and the others' as views of their arenas (adopting any arena a worker grew)."""
        results = [answers[0]]
        for w, (packed, fresh) in enumerate(answers[1:], start=1):
            if fresh is not None:
                self._arenas[w] = fresh
            results.append(_Arena.unpack(self._arenas[w], packed))
        return results

    def _merge(self, parts: list[StepResult]) -> StepResult:
        """One `StepResult` of B worlds from the shards' results, in shard order; every tensor a
        new one (a concatenation), none a view of the workers' arenas."""
        fields = {}
        for f in dataclasses.fields(StepResult):
            values = [getattr(p, f.name) for p in parts]
            if f.name == "info":
                fields["info"] = _merge_info(values, self.starts)
            elif f.name == "extras":
                fields["extras"] = {name: torch.cat([v[name] for v in values]) for name in values[0]}
            elif f.name in ("final_obs", "final_state"):
                # Only rows that are done are read; a shard with no episode ended lends its current ones.
                base = "obs" if f.name == "final_obs" else "state"
                fields[f.name] = (
                    None
                    if all(v is None for v in values)
                    else torch.cat([v if v is not None else getattr(p, base) for v, p in zip(values, parts)])
                )
            else:
                fields[f.name] = torch.cat(values)
        return StepResult(**fields)


def _merge_info(infos: list[dict], starts: list[int]) -> dict:
    """The shards' info dicts as one: per-world tensors concatenated in shard order; the episode
    summaries (`episode`, `episode_env_ids`, only in shards where an episode ended) concatenated
    over those shards, the world indices shifted to the whole batch."""
    keys = list(dict.fromkeys(k for info in infos for k in info))
    out = {}
    for key in keys:
        present = [(info[key], start) for info, start in zip(infos, starts) if key in info]
        values = [v for v, _ in present]
        if key == "episode_env_ids":
            out[key] = torch.cat([v + start for v, start in present])
        elif isinstance(values[0], dict):
            out[key] = _merge_info(values, [s for _, s in present])
        elif isinstance(values[0], torch.Tensor):
            out[key] = torch.cat(values)
        else:
            out[key] = values[0] if all(v == values[0] for v in values) else values
    return out
