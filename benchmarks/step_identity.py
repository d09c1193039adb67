"""Whether a change to the step changed any output, bit for bit: record a fingerprint, compare later.

    python benchmarks/step_identity.py record before.json     # on the code before the change
    python benchmarks/step_identity.py compare before.json    # on the code after it: exit 1 if any differs

A speed-up that is meant to change no value (a subset of the worlds instead of all, one gather
instead of three) is checked here: the script steps a fixed set of cases with seeded random actions
and fingerprints every tensor they produce, each step's `StepResult` (observations, state, rewards,
info) and the network's state after it, and at the end the vehicles', tracks' and targets' state
and the network's traffic counters. A fingerprint is a tensor's dtype, shape and the SHA-1 of its
bytes. Fingerprints depend on the machine and the torch build (vectorised kernels may round
differently), so record and compare on the same machine; a file is not meant to be kept in the
repository.

The cases (`--cases all`, about five minutes on one thread): 12v4-calm over TDMA and over ALOHA for
60 steps without resets; seven presets and options (4v2 to 48v16, calm and interfered, ALOHA, many
obstacles) for 30 steps with auto-reset; and four long runs of 260 steps with episodes of 120 steps
(12v4 over the ideal and the acoustic network, 4v2-interfered, an obstacle-rich 6v3), where most
vehicles collide late in an episode. `--cases quick` is one tiny case, for the smoke test.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import torch

import samarl
from samarl.tensorstate import TensorState

ACOUSTIC_ALOHA = {"network": {"schedule": {"mac": "aloha"}}}
CLUTTER = {"world": {"obstacles": {"count_min": 8}}}


@dataclasses.dataclass(frozen=True)
class Case:
    preset: str
    options: dict
    steps: int
    num_envs: int
    seed: int
    autoreset: bool = True
    episode_steps: int | None = None  # shorter episodes than the preset's

    @property
    def name(self) -> str:
        return f"{self.preset} {json.dumps(self.options, sort_keys=True)} B={self.num_envs} steps={self.steps}"


CASES = {
    "quick": [Case("4v2-calm", {}, steps=3, num_envs=2, seed=1)],
    "all": [
        Case("12v4-calm", {}, steps=60, num_envs=64, seed=3, autoreset=False),
        Case("12v4-calm", ACOUSTIC_ALOHA, steps=60, num_envs=64, seed=3, autoreset=False),
        *(
            Case(preset, options, steps=30, num_envs=16, seed=7)
            for preset, options in [
                ("4v2-calm", {}),
                ("24v8-calm", {}),
                ("48v16-calm", {}),
                ("12v4-interfered", {}),
                ("48v16-calm", ACOUSTIC_ALOHA),
                ("6v3-interfered", ACOUSTIC_ALOHA),
                ("12v4-calm", {**CLUTTER, **ACOUSTIC_ALOHA}),
            ]
        ),
        *(
            Case(preset, options, steps=260, num_envs=48, seed=5, episode_steps=120)
            for preset, options in [
                ("12v4-calm", {"network": {"kind": "ideal"}}),
                ("12v4-calm", {}),
                ("4v2-interfered", {}),
                ("6v3-calm", CLUTTER),
            ]
        ),
    ],
}


def fingerprint(t: torch.Tensor) -> str:
    data = t.detach().contiguous().cpu()
    return f"{data.dtype}|{tuple(data.shape)}|{hashlib.sha1(data.view(torch.uint8).numpy().tobytes()).hexdigest()}"


def _flatten(prefix: str, obj: Any, out: dict[str, str]) -> None:
    if isinstance(obj, torch.Tensor):
        out[prefix] = fingerprint(obj)
    elif isinstance(obj, TensorState) or dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            _flatten(f"{prefix}.{f.name}", getattr(obj, f.name), out)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(f"{prefix}.{k}", v, out)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _flatten(f"{prefix}.{i}", v, out)
    elif isinstance(obj, (int, float, bool, str)) or obj is None:
        out[prefix] = repr(obj)


def run_case(case: Case) -> dict[str, str]:
    """The fingerprints of everything one case produces, by name."""
    overrides = {"episode": {"max_steps": case.episode_steps}} if case.episode_steps else {}
    env = samarl.make_env(
        case.preset, num_envs=case.num_envs, seed=case.seed, autoreset=case.autoreset, **overrides, **case.options
    )
    out: dict[str, str] = {}
    _flatten("reset", env.reset(), out)
    gen = torch.Generator().manual_seed(case.seed + 1)
    for i in range(case.steps):
        _flatten(f"step{i}", env.step(torch.rand(case.num_envs, env.n_agents, 3, generator=gen) * 2 - 1), out)
        _flatten(f"step{i}.network", env.network.state, out)
    for name in ("auv", "track", "targets"):
        _flatten(name, getattr(env.worlds, name), out)
    if hasattr(env.network, "traffic"):  # the acoustic network's counters (the ideal one keeps none)
        _flatten("traffic", env.network.traffic(), out)
    return out


def record(cases: Sequence[Case]) -> dict[str, dict[str, str]]:
    return {case.name: run_case(case) for case in cases}


def differences(reference: dict[str, dict[str, str]], current: dict[str, dict[str, str]]) -> dict[str, list[str]]:
    """Per case, the names whose fingerprint differs or that one side lacks."""
    out = {}
    for case in dict.fromkeys([*reference, *current]):  # in the order of the cases
        ref, cur = reference.get(case, {}), current.get(case, {})
        out[case] = [k for k in dict.fromkeys([*ref, *cur]) if ref.get(k) != cur.get(k)]  # in step order
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("mode", choices=("record", "compare"))
    p.add_argument("path", type=Path, help="the fingerprint file (JSON) to write or to compare with")
    p.add_argument("--cases", choices=tuple(CASES), default="all", help="which cases (default all)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.mode == "compare":
        if not args.path.exists():
            p.error(f"{args.path} does not exist: record it first, on the code to compare with")
        saved = json.loads(args.path.read_text())
        if saved.get("cases") != args.cases:
            p.error(f"{args.path} holds the {saved.get('cases')!r} cases; compare with --cases {saved.get('cases')}")
    current = record(CASES[args.cases])
    if args.mode == "record":
        args.path.write_text(json.dumps({"cases": args.cases, "fingerprints": current}))
        print(f"recorded {sum(len(v) for v in current.values())} tensors of {len(current)} cases in {args.path}")
        return 0
    diff = differences(saved["fingerprints"], current)
    for case, names in diff.items():
        print(
            f"{case}: {len(saved['fingerprints'].get(case, {}))} tensors, {len(names)} differ"
            + (f": {', '.join(names[:5])}" + (" ..." if len(names) > 5 else "") if names else "")
        )
    return 1 if any(diff.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
