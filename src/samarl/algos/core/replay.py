"""The replay buffer: transitions of all agents of one environment, with the named extras
(`samarl.env.spec.EXTRAS`) the algorithm keeps, as tensors on the training device.

One row is one environment at one step (all N agents together, so centralised critics see the
joint action). Storage is circular: row `(ptr + k) % capacity`; the oldest rows are overwritten.

| field            | shape      | dtype   | from                                                     |
|------------------|------------|---------|----------------------------------------------------------|
| obs              | [N, O]     | float32 | before.obs                                               |
| state            | [S]        | float32 | before.state                                             |
| actions          | [N, A]     | float32 | the actions taken                                        |
| reward           | [N]        | float32 | after.reward                                             |
| next_obs         | [N, O]     | float32 | after.final_obs where the episode ended, else after.obs  |
| next_state       | [S]        | float32 | after.final_state where it ended, else after.state       |
| terminated       | []         | bool    | after.terminated (no bootstrap)                          |
| truncated        | []         | bool    | after.truncated (bootstrap from next_obs / next_state)   |
| steps            | []         | int64   | how many rewards `reward` sums (1; up to n with `NStepWindow`) |

and, for each extra the algorithm keeps (`extras_for`), in `TransitionBatch.extras`:

| extra kind       | field          | from                                                      |
|------------------|----------------|-----------------------------------------------------------|
| reward           | NAME           | after.extras[NAME] (a part of the reward, summed with it) |
| state            | NAME           | before.extras[NAME] (of the state acted in)               |
| state, next      | next_NAME      | after.extras[NAME]; before.extras[NAME] where the episode ended |

The tracking task's are reward_scene and reward_general (reward parts), scene (a state label),
topology [N, N] and reception [N] (state extras with their next_ copy). At an episode end the
environment has already reset, so `after.extras["topology"]` belongs to the next episode; the
environment gives no final topology, and the graph of the step before is the closest one to the
final state (the graph changes slowly), so that one is stored.

With n-step returns (`NStepWindow`, `n_step` in the off-policy configuration) a row sums the
rewards of up to n steps, r_t + gamma r_{t+1} + ... + gamma^{m-1} r_{t+m-1}, m = `steps` (fewer than n
where the episode ended sooner), and its next_* fields are those of step t+m-1: the critic's target
bootstraps with gamma^m (`OffPolicyAlgorithm.bootstrap_discount`).

Sampling is uniform by default; `sample(..., weights=w)` draws rows with probability
proportional to w [len(buffer)] (DSBM's dynamic-switching resampling, prioritised replay), and
`TransitionBatch.index` says which rows were drawn so a caller can update its weights.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import torch

from samarl.env.spec import EXTRAS, EnvSpec, StepResult, reward_extras


@dataclasses.dataclass
class TransitionBatch:
    """A batch of b transitions; shapes as in the module docstring with a leading [b]."""

    obs: torch.Tensor
    state: torch.Tensor
    actions: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    next_state: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    steps: torch.Tensor
    index: torch.Tensor  # [b] long, the buffer rows drawn
    extras: dict[str, torch.Tensor]  # the kept extras and their next_ copies, by name


@dataclasses.dataclass(frozen=True)
class Fields:
    """Which stored fields come from where, for a set of kept extras."""

    first: tuple[str, ...]  # of the step the transition starts with
    last: tuple[str, ...]  # of the step it ends with (n-step: the last one in the window)
    rewards: tuple[str, ...]  # summed over the steps of an n-step window
    shared_next: tuple[tuple[str, str], ...]  # (next_*, *): a checkpoint may rebuild from a later row

    @classmethod
    def of(cls, extras: Sequence[str]) -> Fields:
        state = [name for name in extras if EXTRAS[name].kind == "state"]
        nexts = [name for name in state if EXTRAS[name].next]
        return cls(
            first=("obs", "state", "actions", *state),
            last=("next_obs", "next_state", "terminated", "truncated", *(f"next_{name}" for name in nexts)),
            rewards=("reward", *reward_extras(extras)),
            shared_next=(("next_obs", "obs"), ("next_state", "state"), *((f"next_{n}", n) for n in nexts)),
        )


def _narrow(t: torch.Tensor) -> torch.Tensor:
    """An integer tensor in the narrowest signed type that holds its values (a checkpoint's form;
    loading casts it back); other tensors as they are."""
    if t.dtype not in (torch.int64, torch.int32) or t.numel() == 0:
        return t
    lo, hi = int(t.min()), int(t.max())
    for dtype in (torch.int8, torch.int16, torch.int32):
        info = torch.iinfo(dtype)
        if info.min <= lo and hi <= info.max:
            return t.to(dtype)
    return t


def _extras_layout(spec: EnvSpec, extras: Sequence[str]) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
    """The stored fields of the kept extras: each one, and its next_ copy where it has one."""
    layout = {}
    for name in extras:
        extra = EXTRAS[name]
        layout[name] = (extra.sizes(spec.n_agents), extra.dtype)
        if extra.kind == "state" and extra.next:
            layout[f"next_{name}"] = layout[name]
    return layout


def _layout(spec: EnvSpec, extras: Sequence[str]) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
    n, o, s, a = spec.n_agents, spec.obs_dim, spec.state_dim, spec.act_dim
    f, b = torch.float32, torch.bool
    return {
        "obs": ((n, o), f),
        "state": ((s,), f),
        "actions": ((n, a), f),
        "reward": ((n,), f),
        "next_obs": ((n, o), f),
        "next_state": ((s,), f),
        "terminated": ((), b),
        "truncated": ((), b),
        "steps": ((), torch.long),
        **_extras_layout(spec, extras),
    }


def transition_fields(
    before: StepResult, actions: torch.Tensor, after: StepResult, extras: Sequence[str] = ()
) -> dict[str, torch.Tensor]:
    """The stored fields of one batched step, each [B, ...] (see the module tables), with the
    extras named in `extras`."""
    done = after.done  # [B]
    next_obs, next_state = after.obs, after.state
    if after.final_obs is not None:
        next_obs = torch.where(done[:, None, None], after.final_obs, after.obs)
    if after.final_state is not None:
        next_state = torch.where(done[:, None], after.final_state, after.state)
    fields = {
        "obs": before.obs,
        "state": before.state,
        "actions": actions,
        "reward": after.reward,
        "next_obs": next_obs,
        "next_state": next_state,
        "terminated": after.terminated,
        "truncated": after.truncated,
        "steps": torch.ones_like(done, dtype=torch.long),
    }
    for name in extras:
        extra = EXTRAS[name]
        if extra.kind == "reward":
            fields[name] = after.extras[name]
            continue
        fields[name] = before.extras[name]
        if extra.next:
            ended = done.view(-1, *(1,) * len(extra.shape))
            fields[f"next_{name}"] = torch.where(ended, before.extras[name], after.extras[name])
    return fields


class NStepWindow:
    """n-step transitions (Sutton 1988; Mnih et al. 2016; Hessel et al. 2018 "Rainbow") from the
    one-step fields of the batched steps, as they come.

    `push(fields)` takes one batched step's fields (`transition_fields`, each [B, ...]) and, once
    n steps are held, returns the n-step rows that start with the oldest one:

        reward = sum_{k<m} gamma^k r_{t+k},   next_* = those of step t+m-1,   steps = m,

    m = n, or fewer where the world's episode ended inside the window (done at step t+m-1): the
    steps after it belong to the next episode and are not summed. Every row is emitted n-1 steps
    after it was taken; the last n-1 steps before a `clear` (fresh episodes) are dropped.

    The returns are not corrected for the policy that took the actions (no importance weights),
    as in Rainbow and D4PG: a bias that grows with n and with how far the buffer's policy is from
    the current one. The loop is over the n steps of the window, not over worlds or agents."""

    def __init__(self, n: int, gamma: float, extras: Sequence[str] = ()) -> None:
        if n < 2:
            raise ValueError(f"n={n}: an n-step window needs n >= 2 (n = 1 is the one-step transition)")
        self.n, self.gamma = n, gamma
        self.fields = Fields.of(extras)
        self.window: list[dict[str, torch.Tensor]] = []

    def clear(self) -> None:
        self.window = []

    def push(self, fields: dict[str, torch.Tensor]) -> dict[str, torch.Tensor] | None:
        self.window.append(fields)
        if len(self.window) < self.n:
            return None
        first = self.window[0]
        f = self.fields
        out = {name: first[name] for name in f.first}
        out.update({name: torch.zeros_like(first[name]) for name in f.rewards})
        out.update({name: first[name] for name in f.last})  # replaced below, step 0 first
        steps = torch.zeros_like(first["terminated"], dtype=torch.long)  # [B]
        running = torch.ones_like(first["terminated"])  # [B]: the episode of step t goes on
        discount = 1.0
        for step in self.window:
            for name in f.rewards:
                out[name] += discount * step[name] * running[:, None]
            for name in f.last:
                shape = (-1,) + (1,) * (step[name].dim() - 1)
                out[name] = torch.where(running.view(shape), step[name], out[name])
            steps += running
            running = running & ~(step["terminated"] | step["truncated"])
            discount *= self.gamma
        out["steps"] = steps
        self.window.pop(0)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"n": self.n, "window": [{k: v.cpu() for k, v in f.items()} for f in self.window]}

    def load_state_dict(self, state: dict[str, Any], device: torch.device) -> None:
        if state["n"] != self.n:
            raise ValueError(f"checkpoint n-step window n={state['n']} != this window's n={self.n}")
        self.window = [{k: v.to(device) for k, v in f.items()} for f in state["window"]]


class ReplayBuffer:
    """Circular buffer of `capacity` rows of the fields above, with the extras named in `extras`,
    on `device`."""

    def __init__(
        self, spec: EnvSpec, capacity: int, device: torch.device | str = "cpu", extras: Sequence[str] = ()
    ) -> None:
        if capacity < 1:
            raise ValueError(f"capacity={capacity} must be at least 1")
        self.spec, self.capacity, self.device = spec, capacity, torch.device(device)
        self.extras = tuple(extras)
        self.layout = _layout(spec, self.extras)
        self.extra_fields = tuple(_extras_layout(spec, self.extras))  # in TransitionBatch.extras
        self.shared_next = Fields.of(self.extras).shared_next
        self.storage = {
            name: torch.zeros((capacity, *shape), dtype=dtype, device=self.device)
            for name, (shape, dtype) in self.layout.items()
        }
        self.ptr = 0  # next row to write
        self.size = 0  # rows filled
        self.rows_per_add: int | None = None  # B of every add so far (None: none yet; 0: adds differed)

    def __len__(self) -> int:
        return self.size

    def add(self, before: StepResult, actions: torch.Tensor, after: StepResult) -> None:
        """Store the B transitions of one batched step."""
        self.add_fields(transition_fields(before, actions, after, self.extras))

    def add_fields(self, fields: dict[str, torch.Tensor]) -> None:
        """Store B rows given field by field (each [B, ...], names and shapes of the layout)."""
        b = fields["obs"].shape[0]
        rows = (self.ptr + torch.arange(b, device=self.device)) % self.capacity  # [B]
        for name, (shape, dtype) in self.layout.items():
            value = fields[name]
            if tuple(value.shape) != (b, *shape):
                raise ValueError(f"replay field {name}: expected shape {(b, *shape)}, got {tuple(value.shape)}")
            self.storage[name][rows] = value.to(self.device, dtype)
        self.ptr = (self.ptr + b) % self.capacity
        self.size = min(self.size + b, self.capacity)
        # Adds of different sizes (0 from then on): no fixed stride between a row and its successor.
        self.rows_per_add = b if self.rows_per_add in (None, b) else 0

    def sample_indices(
        self, batch_size: int, generator: torch.Generator, weights: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Rows [batch_size] long: uniform with replacement, or proportional to `weights` [len]."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        if weights is None:
            return torch.randint(0, self.size, (batch_size,), generator=generator, device=self.device)
        if weights.shape != (self.size,):
            raise ValueError(f"weights must have shape ({self.size},), got {tuple(weights.shape)}")
        return torch.multinomial(
            weights.to(self.device, torch.float32), batch_size, replacement=True, generator=generator
        )

    def gather(self, index: torch.Tensor) -> TransitionBatch:
        """The rows `index` [b] as a batch."""
        rows = {name: t[index] for name, t in self.storage.items()}
        extras = {name: rows.pop(name) for name in self.extra_fields}
        return TransitionBatch(**rows, index=index, extras=extras)

    def sample(
        self, batch_size: int, generator: torch.Generator, weights: torch.Tensor | None = None
    ) -> TransitionBatch:
        return self.gather(self.sample_indices(batch_size, generator, weights))

    # -------------------------------------------------------------- checkpoints
    # A checkpoint holds the filled rows only (samarl.checkpoint writes a view as a copy), and stores each next_* field only where it differs
    # from the same field of the row that follows in time: with B worlds added per batched step and
    # n-step rows, the row written n * B rows later starts where this one ends, except where an
    # episode ended (its next_* is the final state). That halves a checkpoint and is lossless: the
    # rows are rebuilt exactly. Small integers are stored in the narrowest type that holds them.

    def _successor(self, stride: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(rows, later): the filled rows that have a row `stride` writes later, and that row."""
        order = (self.ptr - self.size + torch.arange(self.size, device=self.device)) % self.capacity  # oldest first
        return order[: self.size - stride], order[stride:]

    def _matching_stride(self) -> tuple[int, torch.Tensor] | None:
        """(stride, rows): the stride (a multiple of the rows per add) at which most next_* rows
        equal a later row's fields, and those rows; None where adds differed in size or fewer than
        half the rows match."""
        b = self.rows_per_add
        if not b:
            return None
        best, best_share = None, 0.5
        for k in range(1, 11):
            if k * b >= self.size:
                break
            rows, later = self._successor(k * b)
            same = self._same_rows(rows, later)
            share = float(same.float().mean())
            if share > best_share:
                best, best_share = (k * b, rows[same]), share
            if share > 0.9:
                break
        return best

    def _same_rows(self, rows: torch.Tensor, later: torch.Tensor) -> torch.Tensor:
        same = torch.ones(len(rows), dtype=torch.bool, device=self.device)
        for nxt, cur in self.shared_next:
            a, b = self.storage[nxt][rows], self.storage[cur][later]
            same &= (a == b).reshape(len(rows), -1).all(1)
        return same

    def state_dict(self) -> dict[str, Any]:
        """The filled rows (next_* where they are not the next row's), plus the pointers."""
        storage = {
            name: _narrow(t[: self.size]).cpu() for name, t in self.storage.items()
        }  # views: see checkpoint.save
        out = {"capacity": self.capacity, "ptr": self.ptr, "size": self.size, "storage": storage}
        match = self._matching_stride()
        if match is not None:
            stride, rows = match
            derived = torch.zeros(self.size, dtype=torch.bool, device=self.device)
            derived[rows] = True
            for nxt, _ in self.shared_next:
                storage[nxt] = storage[nxt][~derived.cpu()]
            out["next_from_later_row"] = {"stride": stride, "derived": derived.cpu()}
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"checkpoint buffer capacity {state['capacity']} != this buffer's {self.capacity}")
        self.ptr, self.size = int(state["ptr"]), int(state["size"])
        shared = state.get("next_from_later_row")
        derived = shared["derived"].to(self.device) if shared is not None else None
        for name, t in self.storage.items():
            if name == "steps" and name not in state["storage"]:
                # A checkpoint written before n-step returns existed: every row is one step.
                t.fill_(1)
                continue
            saved = state["storage"][name].to(self.device, t.dtype)
            if tuple(saved.shape[1:]) != tuple(t.shape[1:]):
                raise ValueError(
                    f"replay field {name}: checkpoint rows {tuple(saved.shape[1:])}, buffer {tuple(t.shape[1:])}"
                )
            t.zero_()
            if derived is not None and name in dict(self.shared_next):
                t[: self.size][~derived] = saved
            else:
                t[: saved.shape[0]] = saved
        if derived is not None:
            rows, later = self._successor(int(shared["stride"]))
            keep = derived[rows]
            for nxt, cur in self.shared_next:
                self.storage[nxt][rows[keep]] = self.storage[cur][later[keep]]
