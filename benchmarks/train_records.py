"""The records of benchmarks/train_throughput.py: what one timed run did, the measurements of
each algorithm on a preset, and how they are tabulated and saved (`table`, `as_json`) and read
back (`cases_from_json`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from benchmarks.common import format_table, median

SCRIPTED = "scripted"
REFERENCE_UPDATE = "maddpg"
PER_TRANSITIONS = 10_000  # the "training seconds per 10k transitions" column


@dataclass
class Run:
    """One timed run: what it did, in wall-clock seconds and in this process's CPU seconds."""

    seconds: float
    cpu_seconds: float | None  # None where the work ran in other processes (MA-A3C's workers)
    count: int  # batched steps (collection) or updates
    transitions: int  # transitions collected (collection, MA-A3C) or learned from (updates)

    def time(self, clock: str) -> float:
        """`cpu`: the process's CPU seconds, which leave out the time other jobs held the core
        (wall-clock where the work ran elsewhere); `wall`: wall-clock seconds."""
        return self.cpu_seconds if clock == "cpu" and self.cpu_seconds is not None else self.seconds


@dataclass
class Measurement:
    runs: list[Run] = field(default_factory=list)

    def rate(self, clock: str) -> float:
        """count per second, median over the runs."""
        return median([r.count / r.time(clock) for r in self.runs])

    def transitions_rate(self, clock: str) -> float:
        return median([r.transitions / r.time(clock) for r in self.runs])

    def seconds_per(self, clock: str) -> float:
        """seconds per counted unit, median over the runs."""
        return median([r.time(clock) / max(r.count, 1) for r in self.runs])


@dataclass
class Result:
    """What was measured for one algorithm (or the scripted controller) on one preset."""

    name: str
    kind: str  # scripted, off-policy, on-policy, asynchronous
    collect: Measurement
    update: Measurement
    transitions_per_update: int = 0  # learned from per update (0: none)
    details: dict[str, Any] = field(default_factory=dict)


@dataclass
class Case:
    preset: str
    n_agents: int
    num_envs: int
    results: dict[str, Result]


def training_seconds(t: Result, num_envs: int, clock: str) -> float | None:
    """Seconds per PER_TRANSITIONS training transitions from the measured rates: collection plus
    one update per batched step of B environments (off-policy), one update per rollout (MAPPO),
    the workers' own rate (MA-A3C)."""
    if not t.update.runs:
        return None
    if t.kind == "asynchronous":
        return PER_TRANSITIONS / t.update.transitions_rate(clock)
    collect = PER_TRANSITIONS / t.collect.transitions_rate(clock)
    per_update = num_envs if t.kind == "off-policy" else t.transitions_per_update
    return collect + PER_TRANSITIONS / per_update * t.update.seconds_per(clock)


def paired_ratio(a: Measurement, b: Measurement, value: Callable[[Run], float]) -> float:
    """Median over the repeats of value(a's run) / value(b's run), the two runs of one repeat
    taken within seconds of each other, so a change of the machine's load between repeats cancels."""
    return median([value(x) / value(y) for x, y in zip(a.runs, b.runs)])


def _ratio(x: float) -> str:
    return f"{x:.3f}×" if x < 0.1 else f"{x:.2f}×" if x < 10 else f"{x:.0f}×"


def table(cases: Sequence[Case], markdown: bool = False, clock: str = "cpu") -> str:
    def collect_rate(run: Run) -> float:
        return run.transitions / run.time(clock)

    def per_update(run: Run) -> float:
        return run.time(clock) / max(run.count, 1)

    headers = [
        "preset",
        "algorithm",
        "collect trans/s",
        "× scripted",
        "ms/update",
        "updates/s",
        "update time × MADDPG",
        "trans/s learned",
        f"train s / {PER_TRANSITIONS // 1000}k trans",
    ]
    rows = []
    for c in cases:
        scripted = c.results[SCRIPTED].collect
        reference = c.results.get(REFERENCE_UPDATE)
        for name, t in c.results.items():
            if clock == "cpu" and t.kind == "asynchronous":
                name += "*"
            row = [
                c.preset,
                name,
                f"{t.collect.transitions_rate(clock):,.0f}",
                _ratio(paired_ratio(t.collect, scripted, collect_rate)),
            ]
            if t.update.runs:
                vs = (
                    "—"
                    if reference is None or t.kind == "asynchronous"
                    else _ratio(paired_ratio(t.update, reference.update, per_update))
                )
                row += [
                    f"{1000 * t.update.seconds_per(clock):,.1f}",
                    f"{t.update.rate(clock):,.1f}",
                    vs,
                    f"{t.update.transitions_rate(clock):,.0f}",
                ]
            else:
                row += ["—"] * 4
            seconds = training_seconds(t, c.num_envs, clock)
            row.append("—" if seconds is None else f"{seconds:,.1f}")
            rows.append(row)
    text = format_table(headers, rows, markdown)
    if any(row[1].endswith("*") for row in rows):
        text += (
            "\n\n* update columns: the workers' collected transitions and gradient steps per wall-clock "
            "second (their CPU time is not this process's)"
        )
    return text


def contention(cases: Sequence[Case]) -> float:
    """Median wall-clock over CPU seconds of the in-process runs: 1 on a free core, more while
    other jobs hold it."""
    return median(
        [
            r.seconds / r.cpu_seconds
            for c in cases
            for t in c.results.values()
            for m in (t.collect, t.update)
            for r in m.runs
            if r.cpu_seconds
        ]
    )


def as_json(cases: Sequence[Case], settings: Any, command: str, machine: dict[str, Any]) -> dict[str, Any]:
    def runs(m: Measurement) -> list[dict[str, float]]:
        return [r.__dict__ for r in m.runs]

    return {
        "command": command,
        "machine": machine,
        "settings": settings.__dict__,
        "units": {
            "seconds": "wall-clock; cpu_seconds: this process's CPU time (null for MA-A3C's workers)",
            "collect": "count = batched steps of num_envs environments; transitions = num_envs * count",
            "update": "count = updates (MA-A3C: worker gradient steps); transitions = learned from "
            "(off-policy: batch_size per update; MAPPO: rollout_length * num_envs; MA-A3C: collected)",
        },
        "cases": [
            {
                "preset": c.preset,
                "n_agents": c.n_agents,
                "num_envs": c.num_envs,
                "algorithms": {
                    name: {
                        "kind": t.kind,
                        "collect": runs(t.collect),
                        "update": runs(t.update),
                        "transitions_per_update": t.transitions_per_update,
                        **t.details,
                    }
                    for name, t in c.results.items()
                },
            }
            for c in cases
        ],
    }


def cases_from_json(payload: dict[str, Any]) -> list[Case]:
    """The cases of a run saved by `as_json`."""

    def measurement(runs: list[dict[str, Any]]) -> Measurement:
        return Measurement([Run(**r) for r in runs])

    cases = []
    for c in payload["cases"]:
        results = {}
        for name, a in c["algorithms"].items():
            details = {k: v for k, v in a.items() if k not in ("kind", "collect", "update", "transitions_per_update")}
            results[name] = Result(
                name,
                a["kind"],
                measurement(a["collect"]),
                measurement(a["update"]),
                a["transitions_per_update"],
                details,
            )
        cases.append(Case(c["preset"], c["n_agents"], c["num_envs"], results))
    return cases
